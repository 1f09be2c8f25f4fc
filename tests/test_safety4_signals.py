"""SIGINT and SIGTERM at several points of ingest, train-encoder, train-policy (BC), export and ablate (the real
console script, nothing patched): exit 130/143 with one line; ``--out`` then holds the old
artefact intact (under --overwrite) or nothing, a sweep a resumable one; nothing temporary is
left beside it once the next run has finished (issue 11).

When a signal is sent is a delay after the command started writing (took its output lock;
ablate: wrote something); a run that finished first (exit 0, or killed by the signal as it
exited, after main() gave back the handlers) must then have written a complete artefact, so
every outcome is checked, whatever the timing, and each command must have been interrupted
at least once."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import pytest

from tests.io.recordings import Cam, Spec, write_recording
from tests.thread_counts import _restore_thread_counts  # noqa: F401 (autouse fixture)

# (signal, delay after the command started writing, seconds): the three points of every command
POINTS = [(signal.SIGINT, 0.0), (signal.SIGTERM, 0.3), (signal.SIGINT, 1.0)]
NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}
TRAIN = ["--backbone", "small", "--image-size", "32", "--steps", "12", "--batch-size", "8",
         "--val-episodes", "none", "--checkpoint-every", "4", "--threads", "1"]
BASELINE = ["--policy", "bc", "--image-size", "32", "--steps", "12", "--batch-size", "8",
            "--checkpoint-every", "4"]
ABLATE = ["--algos", "byol", "--policies", "vinn,bc-rep", "--demos", "1,all", "--seeds", "1",
          "--k", "1", "--backbone", "small", "--image-size", "32", "--steps", "8", "--batch-size", "8",
          "--head-dim", "16", "--bc-steps", "8", "--sim-episodes", "0"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    from holodex_cli.knn.build import build_index
    from holodex_cli.knn.index_store import IndexConfig
    from tests.knn.helpers import make_encoder
    from tests.synthetic import make_dataset

    root = tmp_path_factory.mktemp("signals")
    (root / "recs").mkdir()
    for i in range(3):
        write_recording(root / "recs" / f"ep_{i}.mcap", Spec(cams=[Cam(rate=30, width=64, height=48)],
                                                            duration=3.0))
    ds = make_dataset(root / "ds", episodes=4, frames=30, size=32, state_dim=4, seed=1)
    make_encoder(root / "enc", ds)
    build_index(ds.path, root / "enc", root / "idx", IndexConfig())
    return root


def _argv(command: str, inputs: Path, out: Path) -> list[str]:
    return {"ingest": ["ingest", str(inputs / "recs")],
            "train-encoder": ["train-encoder", str(inputs / "ds"), *TRAIN],
            "export": ["export", str(inputs / "idx")],
            "train-policy": ["train-policy", str(inputs / "ds"), *BASELINE],
            "ablate": ["ablate", str(inputs / "ds"), *ABLATE]}[command] + ["--out", str(out)]


def _old_artefact(command: str, inputs: Path, out: Path) -> None:
    """An artefact of the command's kind at ``out``, made in-process (no run of the command)."""
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.knn.export import export_policy
    from tests.knn.helpers import make_encoder
    from tests.synthetic import make_dataset

    if command == "ingest":
        make_dataset(out, episodes=1, frames=5, size=16, state_dim=4, seed=7)
    elif command == "train-encoder":
        make_encoder(out, Dataset.open(inputs / "ds"), seed=7)
    elif command == "train-policy":
        from holodex_cli.peers.baselines import BaselineConfig, train_baseline

        train_baseline(BaselineConfig(dataset=str(inputs / "ds"), out=str(out), checkpoint_every=0,
                                      bc={"steps": 2, "image_size": 32, "batch_size": 4, "arch": "small"}))
    else:
        export_policy(inputs / "idx", out, {"k": 3})


def _run(argv: list[str], started: Callable[[], bool], signum: int | None = None,
         delay: float = 0.0) -> subprocess.CompletedProcess:
    """Run the console script; with ``signum``, send it ``delay`` s after ``started()`` holds."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.Popen([sys.executable, "-m", "holodex_cli", "-q", *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    if signum is not None:
        deadline = time.monotonic() + 120  # a hang guard only
        while not started() and p.poll() is None:
            assert time.monotonic() < deadline, "the command never started writing"
            time.sleep(0.005)
        time.sleep(delay)
        if p.poll() is None:
            p.send_signal(signum)
    out, err = p.communicate(timeout=120)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def _tree(root: Path) -> set[Path]:
    """Every path under ``root`` while a command is writing there: a directory it renames or
    removes mid-walk (a ``.partial`` becoming the output) makes the walk start again."""
    while True:
        try:
            return set(root.rglob("*"))
        except FileNotFoundError:
            continue


def _snapshot(path: Path) -> dict[str, tuple[str, int]] | None:
    if not path.exists():
        return None
    return {str(p.relative_to(path)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(path.rglob("*")) if p.is_file()}


def _leftovers(parent: Path, out: Path) -> list[str]:
    """Temporary things of a write to ``out``: partial/old directories, the lock, temp files."""
    return sorted(str(p.relative_to(parent)) for p in parent.rglob("*")
                  if p.name.endswith((".partial", ".old", ".lock", ".tmp", ".spill")))


def _kind(out: Path) -> str:
    return json.loads((out / "manifest.json").read_text())["kind"]


def _check_interrupted(r: subprocess.CompletedProcess, signum: int) -> None:
    assert r.returncode == 128 + signum, r.stderr
    assert r.stderr.strip().splitlines() == [f"error: interrupted ({NAMES[signum]}); no partial output was kept"]
    assert r.stdout == ""


KINDS = {"ingest": "dataset", "train-encoder": "encoder", "train-policy": "policy", "export": "policy"}


@pytest.mark.slow  # ~4 runs of the console script per command (about 10 s each on 2 cores)
@pytest.mark.parametrize("command", list(KINDS))
def test_a_signal_leaves_the_old_artefact_or_none(inputs, tmp_path, command):
    out = tmp_path / "out"
    lock = tmp_path / ".out.lock"  # held from start to end of the command
    argv = _argv(command, inputs, out)
    interrupted = 0
    for i, (signum, delay) in enumerate(POINTS):
        if i == 1 and not out.exists():
            _old_artefact(command, inputs, out)  # from here on: --overwrite over an old artefact
        old = _snapshot(out)
        r = _run(argv + ["--overwrite"] * (old is not None), lock.exists, signum, delay)
        if r.returncode in (0, -signum):  # finished first (-signum: the signal came as it exited)
            assert _kind(out) == KINDS[command] and _snapshot(out) != old, r.stderr
            assert _leftovers(tmp_path, out) == []
            continue
        interrupted += 1
        _check_interrupted(r, signum)
        at = f"{command} after {NAMES[signum]} at +{delay} s"
        now = _snapshot(out)
        # the old artefact (or none); a new one only if the signal came after it was published
        assert now == old or (now is not None and _kind(out) == KINDS[command]), at
        assert _leftovers(tmp_path, out) == [], at
    assert interrupted, f"{command} finished before every signal: give it more work"
    r = _run(argv + ["--overwrite"], lock.exists)  # the next run: complete, and nothing left beside it
    assert r.returncode == 0, r.stderr
    assert _kind(out) == KINDS[command] and _leftovers(tmp_path, out) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # OUT.ckpt/ removed on success


@pytest.mark.slow
def test_a_signal_leaves_a_resumable_sweep(inputs, tmp_path):
    """A sweep is a work directory filled cell by cell: interrupted, it holds only finished cells
    (or does not exist), and the next run resumes it to the whole grid."""
    out = tmp_path / "sweep"
    argv = _argv("ablate", inputs, out)
    interrupted = 0
    for signum, delay in POINTS:
        # shards share a sweep, so ablate holds no output lock: it has started once it wrote
        # something new (the sweep's manifest, a cell, a cache entry)
        before = _tree(tmp_path)
        r = _run(argv, lambda: bool(_tree(tmp_path) - before), signum, delay)
        if r.returncode in (0, -signum):  # finished first (-signum: the signal came as it exited)
            assert _kind(out) == "sweep" and _leftovers(tmp_path, out) == []
            break
        interrupted += 1
        _check_interrupted(r, signum)
        assert _leftovers(tmp_path, out) == []
        if out.exists():
            assert _kind(out) == "sweep"
            for cell in (out / "cells").glob("*.json") if (out / "cells").is_dir() else ():
                json.loads(cell.read_text())  # every cell on disk is whole
    assert interrupted, "ablate finished before every signal: give it more work"
    r = _run(argv + ["--json"], lambda: True)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["cells_on_disk"] == s["cells_in_grid"] > 0 and _leftovers(tmp_path, out) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep"]


# -- the windows a signal can hit, deterministically ------------------------------------------
def test_a_signal_while_the_lock_is_taken_leaves_no_lock_file(tmp_path, monkeypatch):
    import holodex_cli.artifacts as artifacts

    real = artifacts.fcntl.flock
    calls = []

    def flock(fd, op):  # the first flock (taking the lock) is interrupted
        calls.append(op)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real(fd, op)

    monkeypatch.setattr(artifacts.fcntl, "flock", flock)
    with pytest.raises(KeyboardInterrupt):
        with artifacts.output_lock(tmp_path / "out"):
            pass
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(artifacts.fcntl, "flock", real)

    def interrupted(out):
        raise KeyboardInterrupt

    monkeypatch.setattr(artifacts, "remove_stale_partials", interrupted)  # right after taking it
    with pytest.raises(KeyboardInterrupt):
        with artifacts.output_lock(tmp_path / "out"):
            pass
    assert list(tmp_path.iterdir()) == []


def test_a_signal_between_the_renames_of_a_replace_puts_the_old_artefact_back(tmp_path, monkeypatch):
    from holodex_cli.artifacts import atomic_directory

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    real = os.replace

    def replace(src, dst):  # the old one is moved aside, then the new one's rename is interrupted
        if str(src).endswith(".partial"):
            raise KeyboardInterrupt
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        with atomic_directory(out, overwrite=True) as tmp:
            (tmp / "new.txt").write_text("new")
    monkeypatch.setattr(os, "replace", real)
    assert [p.name for p in tmp_path.iterdir()] == ["out"] and (out / "old.txt").read_text() == "old"
    assert [p.name for p in out.iterdir()] == ["old.txt"]


class _Stop(Exception):
    pass


def test_a_signal_while_the_old_artefact_is_removed_waits_until_it_is_gone(tmp_path, monkeypatch):
    """A real SIGTERM while the replaced artefact is being removed: the new one is in place, no
    ``.old`` is left beside it, and the signal reaches its handler afterwards (stop 29's CI caught
    ingest leaving ``.out.PID.XXXX.old`` after a SIGTERM at +0.3 s)."""
    import holodex_cli.artifacts as artifacts

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    real_rmtree = shutil.rmtree
    removing = []

    def rmtree(path, *args, **kwargs):
        if str(path).endswith(".old"):
            removing.append(path)
            os.kill(os.getpid(), signal.SIGTERM)  # its handler would run before the next line
        return real_rmtree(path, *args, **kwargs)

    def on_term(signum, frame):
        raise _Stop(signum)

    monkeypatch.setattr(artifacts.shutil, "rmtree", rmtree)
    before = signal.signal(signal.SIGTERM, on_term)
    try:
        with pytest.raises(_Stop):
            with artifacts.atomic_directory(out, overwrite=True) as tmp:
                (tmp / "new.txt").write_text("new")
        assert signal.getsignal(signal.SIGTERM) is on_term  # the hold gave the handler back
    finally:
        signal.signal(signal.SIGTERM, before)
    assert removing, "the old artefact was never removed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert [p.name for p in out.iterdir()] == ["new.txt"]


def test_a_signal_just_after_a_temporary_entry_is_created_leaves_nothing(tmp_path, monkeypatch):
    """The ``.partial``/``.old`` directory and an atomic file's ``.tmp`` are created inside the
    try that removes them: a signal right after the creation leaves no leftover (stop 19's CI
    caught export leaving ``.out.PID.XXXX.partial`` after a SIGINT at +0 s)."""
    import holodex_cli.artifacts as artifacts
    import holodex_cli.manifests as manifests

    out = tmp_path / "out"
    real_mkdir, real_open = os.mkdir, os.open

    def mkdir_then_signal(suffix):
        def mkdir(path, mode=0o777):
            real_mkdir(path, mode)
            if str(path).endswith(suffix):
                raise KeyboardInterrupt
        return mkdir

    monkeypatch.setattr(artifacts.os, "mkdir", mkdir_then_signal(".partial"))
    with pytest.raises(KeyboardInterrupt):
        with artifacts.atomic_directory(out):
            pass
    assert list(tmp_path.iterdir()) == []

    out.mkdir()
    (out / "old.txt").write_text("old")
    monkeypatch.setattr(artifacts.os, "mkdir", mkdir_then_signal(".old"))
    with pytest.raises(KeyboardInterrupt):
        with artifacts.atomic_directory(out, overwrite=True) as tmp:
            (tmp / "new.txt").write_text("new")
    assert [p.name for p in tmp_path.iterdir()] == ["out"] and (out / "old.txt").read_text() == "old"
    monkeypatch.setattr(artifacts.os, "mkdir", real_mkdir)

    def open_then_signal(path, flags, mode=0o777):
        real_open(path, flags, mode)
        raise KeyboardInterrupt

    monkeypatch.setattr(manifests.os, "open", open_then_signal)
    with pytest.raises(KeyboardInterrupt):
        manifests.write_json(out / "old.txt", {"new": 1})
    monkeypatch.setattr(manifests.os, "open", real_open)
    assert [p.name for p in out.iterdir()] == ["old.txt"] and (out / "old.txt").read_text() == "old"
