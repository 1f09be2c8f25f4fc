"""Running the CLI in-process from a test: (exit code, stdout, stderr)."""

import pytest

from holodex_cli.cli import main


def run(capsys, *argv, quiet=True):
    with pytest.raises(SystemExit) as e:
        main(["-q"] * quiet + [str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err
