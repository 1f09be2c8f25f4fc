"""SIGINT exits 130, SIGTERM 143, each with one line; partial outputs are removed (issue 11)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer

from holodex_cli import cli
from holodex_cli.cli import main
from tests.io.recordings import Cam, Spec, write_recording

# Runs the CLI in a child whose ingest (or export) blocks inside its atomic directory until
# the test has seen the partial directory and sent a signal.
CHILD = """
import sys, time
import holodex_cli.io.ingest as ingest_mod
import holodex_cli.knn.export as export_mod
def stall(*a, **k):
    time.sleep(60)
    raise SystemExit("not interrupted")
ingest_mod._Context.episode = stall
export_mod.write_vinn_bundle = stall
from holodex_cli.cli import main
main(sys.argv[1:])
"""


def _partials(root: Path) -> list[Path]:
    return [p for p in root.iterdir() if p.name.endswith((".partial", ".lock", ".old"))]


def _interrupt(argv: list[str], root: Path, signum: int) -> subprocess.CompletedProcess:
    p = subprocess.Popen([sys.executable, "-c", CHILD, *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any(q.name.endswith(".partial") for q in root.iterdir()):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.02)
    p.send_signal(signum)
    out, err = p.communicate(timeout=60)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


@pytest.fixture
def recording(tmp_path):
    d = tmp_path / "recs"
    d.mkdir()
    return write_recording(d / "ep_0.mcap", Spec(cams=[Cam()], duration=1.0))


@pytest.mark.parametrize("signum, code, name", [(signal.SIGINT, 130, "SIGINT"),
                                                (signal.SIGTERM, 143, "SIGTERM")])
def test_interrupted_ingest_exits_with_the_signal_code_and_keeps_nothing(tmp_path, recording,
                                                                         signum, code, name):
    out = tmp_path / "out"
    out.mkdir()
    r = _interrupt(["-q", "ingest", str(recording), "--out", str(out / "ds")], out, signum)
    assert r.returncode == code, r.stderr
    assert r.stderr.strip().splitlines() == [f"error: interrupted ({name}); no partial output was kept"]
    assert r.stdout == "" and "Traceback" not in r.stderr
    assert list(out.iterdir()) == []


def test_interrupted_overwrite_keeps_the_old_artefact(tmp_path):
    from tests.knn.helpers import make_bundle
    from tests.synthetic import make_dataset

    ds = make_dataset(tmp_path / "ds", episodes=1, frames=6)
    work = tmp_path / "work"
    work.mkdir()
    make_bundle(work, ds)
    before = {p.name: p.read_bytes() for p in (work / "policy").rglob("*") if p.is_file()}
    r = _interrupt(["-q", "export", str(work / "policy_index"), "--out", str(work / "policy"),
                    "--overwrite"], work, signal.SIGTERM)
    assert r.returncode == 143 and "interrupted (SIGTERM)" in r.stderr
    assert {p.name: p.read_bytes() for p in (work / "policy").rglob("*") if p.is_file()} == before
    assert _partials(work) == []


def test_keyboard_interrupt_in_process_exits_130(monkeypatch, tmp_path, capsys, recording):
    import holodex_cli.io.ingest as ingest_mod

    def interrupted(self, src):
        (self.tmp / "half-written").write_bytes(b"x")
        raise KeyboardInterrupt

    monkeypatch.setattr(ingest_mod._Context, "episode", interrupted)
    with pytest.raises(SystemExit) as e:
        main(["-q", "ingest", str(recording), "--out", str(tmp_path / "ds")])
    assert e.value.code == 130
    assert capsys.readouterr().err.strip() == "error: interrupted (SIGINT); no partial output was kept"
    assert not _partials(tmp_path) and not (tmp_path / "ds").exists()


def test_sigterm_in_process_unwinds_like_ctrl_c(monkeypatch, tmp_path, capsys, recording):
    import holodex_cli.io.ingest as ingest_mod

    def terminated(self, src):
        (self.tmp / "half-written").write_bytes(b"x")
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        raise AssertionError("SIGTERM did not interrupt")

    monkeypatch.setattr(ingest_mod._Context, "episode", terminated)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SystemExit) as e:
        main(["-q", "ingest", str(recording), "--out", str(tmp_path / "ds")])
    assert e.value.code == 143
    assert "interrupted (SIGTERM)" in capsys.readouterr().err
    assert not _partials(tmp_path) and not (tmp_path / "ds").exists()
    assert signal.getsignal(signal.SIGTERM) == before  # handlers restored after main()


def test_a_signal_lost_in_a_callback_is_sent_again_and_still_unwinds(monkeypatch, tmp_path, capsys,
                                                                     recording):
    """A signal whose handler ran inside a weakref callback (as one did in the import machinery)
    raised where Python ignores exceptions: it printed a traceback and the command ran on. Now
    the signal comes again, outside the callback, and the command unwinds with one line."""
    import weakref

    import holodex_cli.io.ingest as ingest_mod

    class Thing:
        pass

    def swallowed(self, src):
        (self.tmp / "half-written").write_bytes(b"x")
        thing = Thing()
        ref = weakref.ref(thing, lambda _: cli._on_signal(signal.SIGTERM, None))  # noqa: F841
        del thing  # the callback raises Interrupted, which Python ignores
        time.sleep(5)
        raise AssertionError("the signal was not sent again")

    monkeypatch.setattr(ingest_mod._Context, "episode", swallowed)
    before = sys.unraisablehook
    with pytest.raises(SystemExit) as e:
        main(["-q", "ingest", str(recording), "--out", str(tmp_path / "ds")])
    assert e.value.code == 143
    assert capsys.readouterr().err.strip() == "error: interrupted (SIGTERM); no partial output was kept"
    assert not _partials(tmp_path) and not (tmp_path / "ds").exists()
    assert sys.unraisablehook is before  # restored after main()


def test_exit_codes_raised_by_commands_are_kept(monkeypatch, capsys):
    @cli.app.command("_exit_test", hidden=True)
    def _exit_test(code: int = typer.Option(0, "--code")) -> None:
        raise typer.Exit(code)

    try:
        for code in (0, 3, 9):
            with pytest.raises(SystemExit) as e:
                main(["_exit_test", "--code", str(code)])
            assert e.value.code == code
    finally:
        cli.app.registered_commands[:] = [c for c in cli.app.registered_commands
                                          if c.name != "_exit_test"]


def test_a_signal_after_the_command_returned_finds_nothing_to_interrupt(capsys):
    """A SIGTERM that lands while the CLI winds down after a finished command (a sweep's result
    already printed, CI saw one) exits 0 with the result, not "interrupted; nothing kept"."""
    @cli.app.command("_finish_test", hidden=True)
    def _finish_test(ctx: typer.Context, during: bool = typer.Option(False, "--during")) -> None:
        from holodex_cli.commands import _ui

        _ui.result("all written")
        if during:  # still inside the command: that is an interrupt
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        else:  # click runs this once the command's function has returned
            ctx.call_on_close(lambda: os.kill(os.getpid(), signal.SIGTERM))

    cli._mark_finish(cli.app)
    try:
        with pytest.raises(SystemExit) as e:
            main(["_finish_test"])
        assert e.value.code == 0
        assert capsys.readouterr() == ("all written\n", "")
        with pytest.raises(SystemExit) as e:
            main(["_finish_test", "--during"])
        assert e.value.code == 143
        assert "interrupted (SIGTERM)" in capsys.readouterr().err
    finally:
        cli.app.registered_commands[:] = [c for c in cli.app.registered_commands
                                          if c.name != "_finish_test"]


def test_every_command_marks_when_it_has_returned():
    def commands(app):
        for info in app.registered_commands:
            yield info
        for group in app.registered_groups:
            yield from commands(group.typer_instance)

    assert all(hasattr(info.callback, "__wrapped__") for info in commands(cli.app))


def test_console_script_exit_code_on_sigint(tmp_path, recording):
    """The real entry point (python -m holodex_cli), no patching: a bad option still exits 3,
    a finished ingest 0 with its summary on stdout under --json."""
    r = subprocess.run([sys.executable, "-m", "holodex_cli", "-q", "ingest", str(recording),
                        "--out", str(tmp_path / "ds"), "--hz", "-1"], capture_output=True, text=True)
    assert r.returncode == 3 and "--hz" in r.stderr
    r = subprocess.run([sys.executable, "-m", "holodex_cli", "-q", "ingest", str(recording),
                        "--out", str(tmp_path / "ds"), "--json"], capture_output=True, text=True)
    assert r.returncode == 0 and json.loads(r.stdout)["num_episodes"] == 1
