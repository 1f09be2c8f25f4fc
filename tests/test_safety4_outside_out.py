"""No file outside ``--out`` changes during any command, and none appears (temporary files
included): every input, a sibling, the parent folder, the working directory and $TMPDIR keep
their bytes and mtimes (issue 11)."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import pytest

from holodex_cli.cli import main
from tests.io.recordings import Cam, Spec, write_recording
from tests.thread_counts import _restore_thread_counts  # noqa: F401 (autouse fixture)

TRAIN = ["--backbone", "small", "--image-size", "32", "--steps", "2", "--batch-size", "4",
         "--val-episodes", "none", "--checkpoint-every", "1", "--threads", "1"]  # OUT.ckpt/ is made
ABLATE = ["--algos", "byol", "--policies", "vinn", "--demos", "all", "--seeds", "1", "--k", "1",
          "--backbone", "small", "--image-size", "32", "--steps", "2", "--batch-size", "8",
          "--head-dim", "16", "--bc-steps", "1", "--sim-episodes", "0"]
COMMANDS = {  # name -> argv ({w}: the work folder holding the inputs; OUT: the output)
    "ingest": ["ingest", "{root}/recs", "--out", "OUT"],
    "train-encoder": ["train-encoder", "{w}/ds", "--out", "OUT", *TRAIN],
    "build-index": ["build-index", "{w}/ds", "--encoder", "{w}/enc", "--out", "OUT"],
    "export": ["export", "{w}/idx", "--out", "OUT"],
    "act": ["act", "{w}/pol", "{w}/ds", "--out", "OUT.npz"],
    "ablate": ["ablate", "{w}/ds", "--out", "OUT", *ABLATE],
    "report": ["report", "{w}/sweep", "--out", "OUT"],
    "sim record": ["sim", "record", "--task", "touch", "--episodes", "1", "--size", "16", "--cameras",
                   "cam_1", "--no-depth", "--camera-hz", "10", "--out", "OUT"],
}
OVERWRITE = ("ingest", "train-encoder", "build-index", "export", "report", "sim record")


def _run(*argv: object) -> int:
    with pytest.raises(SystemExit) as e:
        main(["-q", *map(str, argv)])
    return e.value.code


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    """root/{recs (2 recordings + a note), work (ds, enc, idx, pol, sweep + a sibling file), cwd,
    tmp, a file in root}: the inputs of every command, built once."""
    from holodex_cli.knn.build import build_index
    from holodex_cli.knn.export import export_policy
    from holodex_cli.knn.index_store import IndexConfig
    from tests.knn.helpers import make_encoder
    from tests.synthetic import make_dataset

    root = tmp_path_factory.mktemp("outside")
    for d in ("recs", "work", "cwd", "tmp"):
        (root / d).mkdir()
    for i in range(2):
        write_recording(root / "recs" / f"ep_{i}.mcap", Spec(cams=[Cam()], duration=1.0))
    for f in ("recs/notes.txt", "work/sibling.txt", "cwd/here.txt", "parent.txt"):
        (root / f).write_text(f"{f}\n")
    w = root / "work"
    ds = make_dataset(w / "ds", episodes=5, frames=12, size=32, state_dim=4, seed=1)
    make_encoder(w / "enc", ds)
    build_index(ds.path, w / "enc", w / "idx", IndexConfig())
    export_policy(w / "idx", w / "pol", {})
    assert _run("ablate", w / "ds", "--out", w / "sweep", *ABLATE) == 0
    return root


def _snapshot(root: Path, out: Path) -> dict[str, tuple[str, int] | None]:
    """path -> (sha256, mtime_ns) for files, None for folders; ``out`` and what is under it left out."""
    snap: dict[str, tuple[str, int] | None] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        for name in dirnames:
            if d / name != out:
                snap[str((d / name).relative_to(root))] = None
        dirnames[:] = [n for n in dirnames if d / n != out]
        for name in filenames:
            p = d / name
            if p != out:
                snap[str(p.relative_to(root))] = (hashlib.sha256(p.read_bytes()).hexdigest(),
                                                  p.stat().st_mtime_ns)
    return snap


@pytest.mark.parametrize("name", list(COMMANDS))
def test_nothing_outside_out_changes(tree, name, monkeypatch):
    monkeypatch.chdir(tree / "cwd")
    monkeypatch.setenv("TMPDIR", str(tree / "tmp"))
    monkeypatch.setattr(tempfile, "tempdir", str(tree / "tmp"))
    out = tree / "work" / f"out_{name.replace(' ', '_')}"
    argv = [a.format(root=tree, w=tree / "work") for a in COMMANDS[name]]
    argv = [str(out) + a[3:] if a.startswith("OUT") else a for a in argv]
    out = Path(argv[argv.index("--out") + 1])
    before = _snapshot(tree, out)
    assert before and not out.exists()
    assert _run(*argv) == 0
    assert out.exists() and _snapshot(tree, out) == before
    if name in OVERWRITE:
        old = _snapshot(out, out / "-")  # replacing the output touches nothing else either
        assert _run(*argv, "--overwrite") == 0
        assert _snapshot(tree, out) == before and _snapshot(out, out / "-").keys() == old.keys()


def test_sim_eval_writes_nothing(tree, monkeypatch):
    monkeypatch.chdir(tree / "cwd")
    monkeypatch.setenv("TMPDIR", str(tree / "tmp"))
    monkeypatch.setattr(tempfile, "tempdir", str(tree / "tmp"))
    before = _snapshot(tree, tree / "-")
    assert _run("sim", "eval", "teacher", "--task", "touch", "--episodes", "1") == 0
    assert _snapshot(tree, tree / "-") == before
