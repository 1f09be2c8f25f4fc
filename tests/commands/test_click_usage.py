"""click's own usage errors exit 3 (bad options, errors.EXIT_USAGE) like every other bad option,
for every command; help exits 0 (issue 29: click's exit 2 read as "bad input")."""

import pytest

from holodex_cli.errors import EXIT_USAGE
from tests.commands.cli import run as run_quiet


def run(capsys, *argv):
    return run_quiet(capsys, *argv, quiet=False)  # as typed: no -q in front


@pytest.mark.parametrize("argv, message", [
    (["ingest", "rec.mcap", "--out", "ds", "--stepz", "5"], "No such option: --stepz"),
    (["ingest", "rec.mcap", "--out", "ds", "--hz", "fast"], "Invalid value for '--hz'"),
    (["ingest", "--out", "ds"], "Missing argument"),
    (["build-index", "ds", "--out", "idx"], "Missing option '--encoder'"),
    (["train-encoder", "ds", "--out", "enc", "--steps", "many"], "Invalid value for '--steps'"),
    (["sim", "eval", "teacher", "--stepz", "5"], "No such option: --stepz"),
    (["sim", "record", "--task", "spin", "--out", "x"], "Missing option '--episodes'"),
    (["ablate", "ds", "--out", "sw", "--seeds", "two"], "Invalid value for '--seeds'"),
    (["no-such-command"], "No such command 'no-such-command'"),
    (["--nope", "inspect", "x"], "No such option: --nope"),
])
def test_click_usage_errors_exit_3_with_the_usage_hint(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, *argv)
    assert code == EXIT_USAGE, err
    assert message in err and "Try 'holodex" in err and "Traceback" not in err
    assert out == "" and not (tmp_path / "ds").exists()


@pytest.mark.parametrize("argv", [["--help"], ["ingest", "--help"], ["sim", "eval", "-h"], [],
                                  ["sim"], ["--version"]])
def test_help_and_a_bare_group_exit_0(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == 0 and ("Usage: holodex" in out + err if argv != ["--version"]
                          else out.startswith("holodex "))
