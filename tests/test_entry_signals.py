"""A signal while the console script is still importing the CLI: one line and 130/143."""

import subprocess
import sys

import pytest

SCRIPT = """
import builtins, os, signal
real = builtins.__import__
def spy(name, *args, **kwargs):
    if name == "holodex_cli.cli":
        os.kill(os.getpid(), signal.{sig})  # arrives while the CLI is being imported
    return real(name, *args, **kwargs)
builtins.__import__ = spy
from holodex_cli.entry import main
main()
"""


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_signal_during_import_exits_with_one_line(sig, code):
    p = subprocess.run([sys.executable, "-c", SCRIPT.format(sig=sig), "--version"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == code, p.stderr
    assert p.stderr.strip() == f"holodex: interrupted ({sig}) while starting"
    assert "Traceback" not in p.stderr


def test_entry_runs_the_cli_and_restores_the_handlers(monkeypatch):
    import signal

    import holodex_cli.cli
    from holodex_cli import entry

    before = signal.getsignal(signal.SIGINT)
    seen = []
    monkeypatch.setattr(holodex_cli.cli, "main", lambda: seen.append(signal.getsignal(signal.SIGINT)))
    entry.main()
    assert seen == [before] and signal.getsignal(signal.SIGINT) is before
