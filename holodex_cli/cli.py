"""The ``holodex`` console script: global options, command registration, error handling.

Command modules import their library code inside the command function so that
``holodex --help`` stays fast (torch is not imported until a command needs it).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import logging
import os
import signal
import sys
import threading
from typing import Iterator, Optional

import typer

try:  # typer >= 0.29 vendors click and raises its own exception classes
    from typer import Abort as _Abort
    from typer import Exit as _Exit
    from typer._click.exceptions import ClickException as _ClickException
    from typer._click.exceptions import NoArgsIsHelpError as _NoArgsIsHelp
    from typer._click.exceptions import UsageError as _ClickUsageError
except ImportError:  # older typer on top of click
    from click.exceptions import Abort as _Abort
    from click.exceptions import ClickException as _ClickException
    from click.exceptions import Exit as _Exit
    from click.exceptions import UsageError as _ClickUsageError

    try:
        from click.exceptions import NoArgsIsHelpError as _NoArgsIsHelp
    except ImportError:  # click < 8.2 prints the help and exits 0 itself
        class _NoArgsIsHelp(Exception):  # type: ignore[no-redef]
            pass

from holodex_cli import __version__
from holodex_cli.commands import _ui
from holodex_cli.commands._flags import FlagFilter
from holodex_cli.errors import EXIT_USAGE, HolodexError, Interrupted, LossyResult, interrupt_handled, interrupt_notes
from holodex_cli.extras import missing_extra

# Each module in holodex_cli.commands that defines ``register(app)``; order is --help order.
COMMAND_MODULES = [
    "inspect", "ingest", "train_encoder", "train_policy", "build_index", "export", "export_dataset", "act",
    "ablate", "report", "rerun", "quickstart", "sim", "serve",
]

# Help is click's plain formatter, not typer's rich panels: those swallow brackets as markup
# ("s[t*+k]"), print "<bool>" beside every flag and cut option names to fit 80 columns. The
# plain formatter wraps the help text instead (up to HELP_WIDTH columns on wider terminals).
HELP_WIDTH = 120

app = typer.Typer(
    name="holodex",
    help="Dexterous-hand demonstrations -> visual nearest-neighbour policies (Holo-Dex / VINN).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": HELP_WIDTH},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"holodex {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    verbose: int = typer.Option(0, "-v", "--verbose", count=True, help="More log output (-vv for debug logs)."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="No progress or notes: only the result line(s) and errors."),
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors."),
    version: Optional[bool] = typer.Option(None, "--version", callback=_version_callback,
                                           is_eager=True, help="Print the version and exit."),
) -> None:
    _ui._state["verbosity"] = -1 if quiet else verbose
    _ui._state["debug"] = debug
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    from rich.logging import RichHandler

    handler = RichHandler(console=_ui.err_console, show_path=False, show_time=verbose > 0)
    handler.addFilter(FlagFilter())  # library warnings name the running command's flags
    logging.basicConfig(level=level, format="%(message)s", datefmt="[%X]", force=True,
                        handlers=[handler])


def _register_commands() -> None:
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"holodex_cli.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"holodex_cli.commands.{name}":
                continue  # that stage is not part of this build
            raise
        module.register(app)


def _plain_help(typer_app: typer.Typer) -> None:
    """Help strings written for rich markup (``\\[`` escapes a bracket) read literally in the
    plain formatter: drop the escapes, for every command and option (sub-apps included)."""
    import inspect as _inspect

    from typer.models import ParameterInfo

    def plain(text: object) -> object:
        return text.replace("\\[", "[") if isinstance(text, str) else text

    for info in typer_app.registered_commands:
        info.help = plain(info.help)
        if info.callback is not None:
            info.callback.__doc__ = plain(info.callback.__doc__)
            for param in _inspect.signature(info.callback).parameters.values():
                if isinstance(param.default, ParameterInfo):
                    param.default.help = plain(param.default.help)
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _plain_help(group.typer_instance)


def _finishing(callback):
    """A command's function, marking when it has returned: its outputs are then complete, and a
    signal arriving while the CLI exits has nothing left to interrupt (exit 0, no line)."""
    @functools.wraps(callback)
    def run(*args, **kwargs):
        rv = callback(*args, **kwargs)
        _finished[:] = [True]
        return rv
    return run


def _mark_finish(typer_app: typer.Typer) -> None:
    for info in typer_app.registered_commands:
        if info.callback is not None and not hasattr(info.callback, "__wrapped__"):
            info.callback = _finishing(info.callback)
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _mark_finish(group.typer_instance)


_register_commands()
_plain_help(app)
_mark_finish(app)


def _fail(message: str, code: int) -> None:
    from rich.markup import escape  # a message is plain text: "holodex-vinn[lerobot]" is no markup tag

    _ui.err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    sys.exit(code)


_SIGNAL_NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}
_received: list[int] = []  # signals caught during this main()
_finished: list[bool] = []  # the command's function returned (``_finishing``)


def _on_signal(signum: int, frame: object) -> None:
    """First SIGINT/SIGTERM: unwind like Ctrl-C (partial outputs are removed on the way out).
    A second one while that cleanup runs quits at once (the next run removes what is left)."""
    if _finished:
        return  # the outputs are complete: nothing to unwind
    if _received:
        os._exit(128 + signum)
    _received.append(signum)
    raise Interrupted(signum)


def _redeliver(unraisable: object) -> None:
    """``sys.unraisablehook``: an ``Interrupted`` raised while Python ran a callback whose
    exceptions it ignores (a weakref callback in the import machinery, a ``__del__``) is lost
    there, with a traceback on stderr. Send the signal again instead, from another thread, so
    that it lands once the callback has returned: the command still unwinds, quietly."""
    exc = getattr(unraisable, "exc_value", None)
    if isinstance(exc, Interrupted) and _received:
        _received.clear()  # the signal sent again is the first, not a second one
        try:  # (its handler must not run in here: the timer waits until this hook has returned)
            threading.Timer(0.01, os.kill, (os.getpid(), exc.signum)).start()
            return
        except RuntimeError:  # no new threads (the interpreter is shutting down)
            _received.append(exc.signum)
    _unraisable_before[0](unraisable)


_unraisable_before = [sys.__unraisablehook__]  # the hook _redeliver replaced, for everything else


@contextlib.contextmanager
def _signal_handlers() -> Iterator[None]:
    _received.clear()
    _finished.clear()
    interrupt_notes()  # (notes of an earlier main() in this process are not this run's)
    interrupt_handled(False)
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _on_signal) for s in _SIGNAL_NAMES}
    old_hook = sys.unraisablehook
    if old_hook is not _redeliver:  # (not when main() runs inside main())
        _unraisable_before[0] = old_hook
    sys.unraisablehook = _redeliver
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sys.unraisablehook = old_hook


def _interrupted(signum: int | None = None) -> None:
    """One line: the signal, and what the command kept (its ``errors.on_interrupt`` notes: a
    checkpoint, finished stages, and how to continue) or that nothing was kept."""
    signum = signum or (_received[0] if _received else signal.SIGINT)
    kept = "; ".join(interrupt_notes()) or "no partial output was kept"
    _fail(f"interrupted ({_SIGNAL_NAMES.get(signum, signum)}); {kept}", 128 + int(signum))


def _click_exit_code(e: Exception) -> int:
    """click's own errors under this tool's exit codes: an unknown option, a value that does not
    parse, a missing argument are bad options (EXIT_USAGE, 3, as ``errors.UsageError``; click says
    2); a bare ``holodex`` or ``holodex sim`` shows the help, as ``--help`` does (0)."""
    if isinstance(e, _NoArgsIsHelp):
        return 0
    if isinstance(e, _ClickUsageError):
        return EXIT_USAGE
    return int(getattr(e, "exit_code", 1))


def main(argv: list[str] | None = None) -> None:
    """Run the CLI and exit with its code: 0 on success, the error's code on an expected
    failure, 130 on SIGINT and 143 on SIGTERM (with one line on stderr)."""
    # the command line as given, for an interrupt's "continue with: holodex ..." (commands/_ui.py)
    _ui._state["argv"] = list(sys.argv[1:] if argv is None else argv)
    with _signal_handlers():
        try:
            rv = app(args=argv, prog_name="holodex", standalone_mode=False)
        except LossyResult as e:
            _ui.err_console.print(f"[bold yellow]warning:[/] {e}", highlight=False, soft_wrap=True)
            sys.exit(e.exit_code)
        except HolodexError as e:
            if _ui._state["debug"]:
                raise
            _fail(str(e), e.exit_code)
        except _Exit as e:
            sys.exit(e.exit_code)
        except _Abort:
            if _received:
                _interrupted()
            _fail("aborted", 130)
        except _ClickException as e:
            e.show()
            sys.exit(_click_exit_code(e))
        except KeyboardInterrupt as e:
            _interrupted(getattr(e, "signum", None))
        except ModuleNotFoundError as e:  # a library of an extra this install lacks: one line
            words = [a for a in _ui._state["argv"] if not a.startswith("-")][:1]
            message = missing_extra(e, " ".join(["holodex", *words]))
            if message is None or _ui._state["debug"]:
                raise
            _fail(message, EXIT_USAGE)
        # typer turns KeyboardInterrupt into a returned 130; a signal some command swallowed
        # is still an interrupt, unless it was that command's normal stop (serve)
        if (_received and not interrupt_handled(None)) or rv == 130:
            _interrupted()
        if isinstance(rv, int) and not isinstance(rv, bool) and rv != 0:
            sys.exit(rv)  # a command's ``raise typer.Exit(code)``, returned by typer
        sys.exit(0)
