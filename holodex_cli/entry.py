"""The console script's first module: catches a signal that arrives while the CLI is importing.

``holodex_cli.cli`` installs its SIGINT/SIGTERM handling in ``main()``, but importing it (typer,
the command modules) takes a moment; a Ctrl-C in that window would print a traceback and a
SIGTERM would kill the process silently. This module imports nothing heavy itself.
"""

from __future__ import annotations

import signal
import sys

CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _during_import(signum, frame):
    sys.stderr.write(f"holodex: interrupted ({signal.Signals(signum).name}) while starting\n")
    sys.stderr.flush()
    raise SystemExit(CODES.get(signum, 1))


def main() -> None:
    previous = {s: signal.signal(s, _during_import) for s in CODES}
    try:
        from holodex_cli.cli import main as cli_main
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    cli_main()
