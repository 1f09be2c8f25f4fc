"""Expected failures and their exit codes.

Library code raises these; the CLI prints ``str(error)`` as one line and exits with
``error.exit_code`` (a traceback only with ``--debug``). Messages name the file and the fix.
A message names a setting by its field in backticks (`batch_size`), never by a flag: the command
layer shows it as that command's flag (``--batch-size``; ``commands/_flags.py``).
"""

from __future__ import annotations

# Exit codes. 0 is success; 1 is reserved for unexpected crashes (a bug).
EXIT_INPUT = 2  # bad input file/directory: unreadable, corrupt, wrong format version
EXIT_USAGE = 3  # bad options: unknown topic, camera, algorithm, impossible request
EXIT_EXISTS = 4  # output exists and --overwrite was not given
EXIT_LOSSY = 5  # done, but lossy (e.g. --salvage kept only a readable prefix)
EXIT_TRAINING = 6  # training diverged (non-finite loss); last good checkpoint kept
EXIT_INTEGRITY = 7  # an artefact failed its hash check


class HolodexError(Exception):
    """Base class for expected failures; ``exit_code`` says which kind."""

    exit_code = EXIT_INPUT

    def __init__(self, message: str, *, path: object | None = None):
        self.path = path
        super().__init__(f"{path}: {message}" if path is not None else message)


class InputError(HolodexError):
    """An input file or directory is unreadable, corrupt, or of the wrong kind."""

    exit_code = EXIT_INPUT


class UsageError(HolodexError):
    """The options ask for something the inputs cannot give."""

    exit_code = EXIT_USAGE


class OutputExistsError(HolodexError, FileExistsError):
    """The output exists (or appeared while the command ran); also a FileExistsError."""

    exit_code = EXIT_EXISTS

    def __init__(self, path: object, message: str = "already exists; pass `overwrite` to replace it"):
        super().__init__(message, path=path)


class OutputBusyError(OutputExistsError):
    """Another holodex process is writing the same output right now."""

    def __init__(self, path: object, pid: int | None = None, lock: object = None):
        who = f"another holodex process (pid {pid})" if pid else "another holodex process"
        super().__init__(path, f"is being written by {who} (lock {lock}); wait for it to finish "
                               f"or choose another `out`")


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; unwinds like Ctrl-C so partial outputs are removed."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
        self.exit_code = 128 + int(signum)


class FormatVersionError(InputError):
    """An artefact was written by an incompatible version of holodex."""


class TrainingError(HolodexError):
    exit_code = EXIT_TRAINING


class IntegrityError(HolodexError):
    exit_code = EXIT_INTEGRITY


class LossyResult(HolodexError):
    """Raised after a command finished but had to drop data (``--salvage``).

    The output was written; the CLI reports the message and exits with EXIT_LOSSY.
    """

    exit_code = EXIT_LOSSY

    def __init__(self, message: str, *, path: object | None = None, result: object = None):
        super().__init__(message, path=path)
        self.result = result
