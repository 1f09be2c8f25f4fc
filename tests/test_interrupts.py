"""Interrupts that tell the truth (issue 29): a command stopped by SIGINT/SIGTERM says what it
kept and how to continue (train-encoder's checkpoints, the quickstart's finished stages, a
sweep's cells), "no partial output was kept" only where so, and serve's stop is no error
(tests/runtime/test_serve.py). Real signals to the console script in a child whose chosen
function stalls (so the signal lands at a known point), tiny settings throughout."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from holodex_cli.cli import main
from tests.io.recordings import Cam, Spec, write_recording
from tests.thread_counts import _restore_thread_counts  # noqa: F401 (autouse fixture)

REPO = Path(__file__).resolve().parents[1]

# The quickstart's small settings for tests (as tests/test_quickstart.py), as its defaults.
TINY_QUICKSTART = dict(image_size=32, encoder_steps=3, encoder_batch_size=8, bc_steps=3,
                       demos=[1, "all"], k=[1, 3], sim_episodes=0, head_dim=64)

# The console script in a child: HOLODEX_STALL="module:function:when" makes that function touch
# HOLODEX_MARKER and sleep (when "before": instead of running; "after:N": once it has run and
# its first argument's step reached N, for save_checkpoint), so the test's signal lands there.
CHILD = """
import json, os, sys, time
from pathlib import Path
import holodex_cli.quickstart as qs
Real = qs.QuickstartConfig
tiny = json.loads(os.environ["HOLODEX_TINY"])
qs.QuickstartConfig = lambda **kw: Real(**{**tiny, **kw})
stall = os.environ.get("HOLODEX_STALL")
if stall:
    import importlib
    module, name, when = stall.split(":", 2)
    mod = importlib.import_module(module)
    real = getattr(mod, name)
    def stalled(*args, **kwargs):
        if when.startswith("after"):
            result = real(*args, **kwargs)
            if args[1] < int(when.split(":")[1]):
                return result
        Path(os.environ["HOLODEX_MARKER"]).touch()
        time.sleep(60)
        raise SystemExit("not interrupted")
    setattr(mod, name, stalled)
from holodex_cli.cli import main
main(sys.argv[1:])
"""


def _child(argv: list[str], tmp_path: Path, stall: str | None = None, signum: int | None = None
           ) -> subprocess.CompletedProcess:
    marker = tmp_path / "stalled"
    marker.unlink(missing_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HOLODEX_TINY": json.dumps(TINY_QUICKSTART),
           "HOLODEX_MARKER": str(marker), **({"HOLODEX_STALL": stall} if stall else {})}
    env.pop("COLUMNS", None)
    p = subprocess.Popen([sys.executable, "-c", CHILD, *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    if signum is not None:
        deadline = time.monotonic() + 180  # a hang guard only
        while not marker.exists():
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "the child never reached its stall"
            time.sleep(0.02)
        p.send_signal(signum)
    out, err = p.communicate(timeout=180)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def _continue_argv(line: str) -> list[str]:
    """The arguments of the "continue with: holodex ..." command an interrupt line names."""
    m = re.search(r"continue (?:from it )?with: (holodex .*?) \(or delete ", line)
    assert m, line
    words = shlex.split(m.group(1))
    assert words[0] == "holodex"
    return words[1:]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("recordings")
    for i in range(4):
        write_recording(d / f"take_{i}.mcap", Spec(cams=[Cam(rate=10.0)], duration=3.0))
    return d


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from tests.synthetic import make_dataset

    return make_dataset(tmp_path_factory.mktemp("ds") / "ds", episodes=3, frames=20, size=32,
                        state_dim=4, seed=1).path


# -- quickstart ----------------------------------------------------------------------------------
def test_an_interrupted_quickstart_says_what_it_kept_and_its_resume_command_continues_it(
        recordings, tmp_path, monkeypatch, capsys):
    """Issue 29: Ctrl-C left OUT/ (dataset, sweep) with "no partial output was kept", and the
    rerun was refused (exit 4). Now the line names what was kept and left, and its command
    finishes the run without doing the finished stages again."""
    import holodex_cli.quickstart as qs

    out = tmp_path / "qs"
    argv = ["-q", "quickstart", "--out", str(out), "--data", str(recordings), "--json"]
    r = _child(argv, tmp_path, stall="holodex_cli.knn.build:build_index:before",
               signum=signal.SIGINT)
    assert r.returncode == 130, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and r.stdout == "", r.stderr
    cells = len(list((out / "sweep" / "cells").glob("*.json")))
    assert cells > 0
    assert re.fullmatch(
        rf"error: interrupted \(SIGINT\); kept {re.escape(str(out))}/ \([0-9.]+ [kMG]B: the dataset, "
        rf"the encoder, {cells} sweep cells\); still to do: the index, the policy bundle, the "
        rf"report; continue with: holodex -q quickstart --out {re.escape(str(out))} --data "
        rf"{re.escape(str(recordings))} --json --resume \(or delete {re.escape(str(out))}/\)",
        lines[0])
    encoder_manifest = out / "sweep" / "encoders" / "byol-s0" / "manifest.json"
    trained = encoder_manifest.stat().st_mtime_ns

    # other settings are refused with one line, naming the option, before any work
    Real = qs.QuickstartConfig
    monkeypatch.setattr(qs, "QuickstartConfig", lambda **kw: Real(**{**TINY_QUICKSTART, **kw}))
    with pytest.raises(SystemExit) as e:
        main(["-q", "quickstart", "--out", str(out), "--resume", "--steps", "7"])
    assert e.value.code == 3
    assert capsys.readouterr().err.strip().splitlines() == [
        f"error: {out}: this quickstart was started with other settings (--steps 3 -> 7); give the "
        f"same ones to continue it (--resume takes the saved ones), --overwrite to start again, or "
        f"choose another --out"]

    r = _child(_continue_argv(lines[0]), tmp_path)  # the command the line gave
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["resumed"] == ["the dataset", "the encoder", f"{cells} sweep cells"]
    assert s["counters"]["encoder_trainings"] == 0 and (out / "report" / "report.html").is_file()
    assert encoder_manifest.stat().st_mtime_ns == trained  # not trained again
    assert qs.finished_stages(out)["left"] == []

    # --resume alone takes the saved settings (--data included); a finished run is all kept
    with pytest.raises(SystemExit) as e:
        main(["-q", "quickstart", "--out", str(out), "--resume", "--json"])
    assert e.value.code == 0
    s = json.loads(capsys.readouterr().out)
    assert s["skipped"] == ["dataset", "index", "policy", "report"]
    assert s["config"]["data"] == str(recordings.resolve())


def test_a_quickstart_interrupted_before_its_dataset_leaves_nothing(recordings, tmp_path):
    out = tmp_path / "qs"
    r = _child(["-q", "quickstart", "--out", str(out), "--data", str(recordings)], tmp_path,
               stall="holodex_cli.io.ingest:ingest:before", signum=signal.SIGTERM)
    assert r.returncode == 143, r.stderr
    assert r.stderr.strip().splitlines() == ["error: interrupted (SIGTERM); no partial output was kept"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stalled"]  # (the test's marker)


# -- train-encoder -------------------------------------------------------------------------------
TRAIN = ["--backbone", "small", "--image-size", "32", "--steps", "8", "--batch-size", "8",
         "--val-episodes", "none", "--threads", "1", "--opt", "proj_hidden_dim=16",
         "--opt", "pred_hidden_dim=16"]


def test_an_interrupted_training_names_its_checkpoint_and_the_resume_command(dataset, tmp_path):
    """Issue 29: Ctrl-C left OUT.ckpt/ and said "no partial output was kept"."""
    out = tmp_path / "enc"
    argv = ["-q", "train-encoder", str(dataset), "--out", str(out), *TRAIN, "--checkpoint-every", "4"]
    r = _child(argv, tmp_path, stall="holodex_cli.models.trainer:save_checkpoint:after:4",
               signum=signal.SIGINT)
    assert r.returncode == 130, r.stderr
    lines = r.stderr.strip().splitlines()
    ckpt = Path(f"{out}.ckpt")
    assert len(lines) == 1 and r.stdout == "", r.stderr
    assert re.fullmatch(
        rf"error: interrupted \(SIGINT\); kept 1 checkpoint in {re.escape(str(ckpt))}/ \([0-9.]+ "
        rf"[kMG]B, the newest at step 4: model, heads and optimiser state\); continue from it "
        rf"with: {re.escape(shlex.join(['holodex', *argv, '--resume']))} \(or delete "
        rf"{re.escape(str(ckpt))}/\)", lines[0])
    assert [p.name for p in ckpt.iterdir()] == ["step_00000004.pt"] and not out.exists()

    r = _child(_continue_argv(lines[0]), tmp_path)
    assert r.returncode == 0, r.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "encoder" and manifest["training"]["steps"] == 8
    assert not ckpt.exists()  # removed after success


def test_a_training_interrupted_before_its_first_checkpoint_keeps_nothing(dataset, tmp_path):
    out = tmp_path / "enc"
    argv = ["-q", "train-encoder", str(dataset), "--out", str(out), *TRAIN, "--checkpoint-every", "4"]
    r = _child(argv, tmp_path, stall="holodex_cli.models.trainer:lr_at:before", signum=signal.SIGTERM)
    assert r.returncode == 143, r.stderr
    assert r.stderr.strip().splitlines() == ["error: interrupted (SIGTERM); no partial output was kept"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stalled"]  # no OUT, no OUT.ckpt/
