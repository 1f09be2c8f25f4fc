"""The ``holodex`` console script: global options, command registration, error handling.

Command modules import their library code inside the command function so that
``holodex --help`` stays fast (torch is not imported until a command needs it).
"""

from __future__ import annotations

import importlib
import logging
import sys
from typing import Optional

import typer

try:  # typer >= 0.29 vendors click and raises its own exception classes
    from typer import Abort as _Abort
    from typer import Exit as _Exit
    from typer._click.exceptions import ClickException as _ClickException
except ImportError:  # older typer on top of click
    from click.exceptions import Abort as _Abort
    from click.exceptions import ClickException as _ClickException
    from click.exceptions import Exit as _Exit

from holodex_cli import __version__
from holodex_cli.commands import _ui
from holodex_cli.errors import HolodexError, LossyResult

# Each module in holodex_cli.commands that defines ``register(app)``; order is --help order.
COMMAND_MODULES = [
    "inspect", "ingest", "train_encoder", "build_index", "export", "act",
    "ablate", "report", "quickstart", "sim",
]

app = typer.Typer(
    name="holodex",
    help="Dexterous-hand demonstrations -> visual nearest-neighbour policies (Holo-Dex / VINN).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"holodex {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    verbose: int = typer.Option(0, "-v", "--verbose", count=True, help="More log output (-vv for debug logs)."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Only errors; no progress bars."),
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors."),
    version: Optional[bool] = typer.Option(None, "--version", callback=_version_callback,
                                           is_eager=True, help="Print the version and exit."),
) -> None:
    _ui._state["verbosity"] = -1 if quiet else verbose
    _ui._state["debug"] = debug
    level = logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    from rich.logging import RichHandler

    logging.basicConfig(level=level, format="%(message)s", datefmt="[%X]", force=True,
                        handlers=[RichHandler(console=_ui.err_console, show_path=False,
                                              show_time=verbose > 0)])


def _register_commands() -> None:
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"holodex_cli.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"holodex_cli.commands.{name}":
                continue  # that stage is not part of this build
            raise
        module.register(app)


_register_commands()


def _fail(message: str, code: int) -> None:
    _ui.err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    sys.exit(code)


def main(argv: list[str] | None = None) -> None:
    try:
        app(args=argv, standalone_mode=False)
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
        _fail("aborted", 130)
    except _ClickException as e:
        e.show()
        sys.exit(e.exit_code)
    except KeyboardInterrupt:
        _fail("interrupted; no partial output was kept", 130)
    sys.exit(0)
