"""Expected failures and their exit codes.

Library code raises these; the CLI prints ``str(error)`` as one line and exits with
``error.exit_code`` (a traceback only with ``--debug``). Messages name the file and the fix.
A message names a setting by its field in backticks (`batch_size`), never by a flag: the command
layer shows it as that command's flag (``--batch-size``; ``commands/_flags.py``).
"""

from __future__ import annotations

import contextlib
import logging
from typing import Callable, Iterator, Optional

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
    """SIGINT or SIGTERM arrived; unwinds like Ctrl-C so partial outputs are removed (what a
    command keeps on purpose, a checkpoint or finished work to resume, it says: ``on_interrupt``)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
        self.exit_code = 128 + int(signum)


_kept: list[str] = []  # what the interrupted command kept, innermost block first (for the CLI)


@contextlib.contextmanager
def on_interrupt(kept: Callable[[], Optional[str]]) -> Iterator[None]:
    """Around work that keeps something when interrupted (checkpoints, finished stages): on
    KeyboardInterrupt (SIGINT, SIGTERM) record ``kept()``, what is left on disk and how to go on,
    for the CLI's one line; ``kept()`` returns None where nothing was kept after all."""
    try:
        yield
    except KeyboardInterrupt:
        try:
            note = kept()
        except Exception as e:  # noqa: BLE001 - the interrupt must still unwind
            logging.getLogger(__name__).debug("could not tell what was kept", exc_info=True)
            note = f"output may be left behind (could not tell what: {e})"
        if note:
            _kept.append(note)
        raise


_handled: list[bool] = []  # a command took the signal as its normal stop (``interrupt_handled``)


def interrupt_handled(value: Optional[bool] = True) -> bool:
    """A command for which a signal is the normal way to stop (``serve``) calls this once it has
    stopped; the CLI then exits as the command returns, with no "interrupted" line. The CLI
    reads (``value`` None) and resets (False) it."""
    if value is not None:
        _handled[:] = [True] if value else []
    return bool(_handled)


def interrupt_notes(clear: bool = True) -> list[str]:
    """What interrupted blocks kept (``on_interrupt``), innermost first; emptied unless ``clear``
    is False."""
    notes = list(_kept)
    if clear:
        _kept.clear()
    return notes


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
