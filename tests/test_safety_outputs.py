"""Outputs never destroy inputs; concurrent runs and stale partial directories (issue 11)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from holodex_cli import artifacts
from holodex_cli.artifacts import (atomic_directory, output_lock, refuse_output_over_inputs,
                                   remove_stale_partials)
from holodex_cli.cli import main
from holodex_cli.errors import (EXIT_EXISTS, EXIT_USAGE, OutputBusyError, OutputExistsError,
                                UsageError)
from tests.io.recordings import Cam, Spec, write_recording


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main(["-q"] + [str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def snapshot(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def recs(tmp_path):
    d = tmp_path / "recs"
    d.mkdir()
    write_recording(d / "ep_0.mcap", Spec(cams=[Cam()], duration=1.0))
    return d


# -- the helper ------------------------------------------------------------------------------
def test_refuse_output_equal_containing_or_inside_inputs(tmp_path):
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "f.mcap").write_bytes(b"x")
    for out, how in ((tmp_path / "a", "is"), (tmp_path, "contains"), (tmp_path / "a" / "b" / "c", "lies inside")):
        with pytest.raises(UsageError, match=f"`out` .* {how} the input .*choose an `out` outside"):
            refuse_output_over_inputs(out, [tmp_path / "a"])
        if how != "lies inside":
            with pytest.raises(UsageError, match=f"{how} the input"):
                refuse_output_over_inputs(out, [], folders=[tmp_path / "a"])
    refuse_output_over_inputs(tmp_path / "a" / "new", [tmp_path / "a" / "b"], folders=[tmp_path / "a"])
    with pytest.raises(UsageError, match="is the input"):
        refuse_output_over_inputs(tmp_path / "f.mcap", [None, tmp_path / "f.mcap"])
    os.symlink(tmp_path / "a", tmp_path / "link")
    with pytest.raises(UsageError, match="is the input"):
        refuse_output_over_inputs(tmp_path / "link", [tmp_path / "a"])
    refuse_output_over_inputs(tmp_path / "ab", [tmp_path / "a", tmp_path / "f.mcap"])  # a sibling: fine


def test_atomic_directory_refuses_inputs_before_touching_anything(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "data").write_bytes(b"keep")
    with pytest.raises(UsageError):
        with atomic_directory(src, overwrite=True, inputs=[src]):
            raise AssertionError("must not run")
    assert snapshot(tmp_path) == {"src/data": b"keep"}


# -- every stage through the CLI -----------------------------------------------------------
def test_ingest_refuses_out_over_its_recordings(tmp_path, capsys, recs):
    before = snapshot(tmp_path)
    for out in (recs, recs / "ep_0.mcap", tmp_path):
        for extra in ((), ("--overwrite",)):
            code, _, err = run(capsys, "ingest", recs, "--out", out, *extra)
            assert code == EXIT_USAGE, (out, extra, err)
            assert "the input" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "ingest", recs / "ep_0.mcap", "--out", recs / "ep_0.mcap", "--overwrite")
    assert code == EXIT_USAGE and "is the input" in err
    (recs / "ep_0").mkdir()  # a video sidecar folder
    (recs / "ep_0" / "cam.mp4").write_bytes(b"video")
    before = snapshot(tmp_path)
    code, _, err = run(capsys, "ingest", recs, "--out", recs / "ep_0", "--overwrite")
    assert code == EXIT_USAGE and "is the input" in err
    assert snapshot(tmp_path) == before
    # (the fake sidecar is not a decodable video: remove it before a real ingest)
    (recs / "ep_0" / "cam.mp4").unlink()
    (recs / "ep_0").rmdir()
    before = snapshot(tmp_path)
    # a new dataset inside the folder of recordings overlaps none of them: allowed
    assert run(capsys, "ingest", recs, "--out", recs / "ds")[0] == 0
    assert {k: v for k, v in snapshot(tmp_path).items() if not k.startswith("recs/ds/")} == before


def test_later_stages_refuse_out_over_inputs(tmp_path, capsys):
    from tests.knn.helpers import make_encoder
    from tests.synthetic import make_dataset

    ds = make_dataset(tmp_path / "ds", episodes=2, frames=6)
    enc = make_encoder(tmp_path / "enc", ds)
    assert run(capsys, "build-index", ds.path, "--encoder", enc, "--out", tmp_path / "idx")[0] == 0
    before = snapshot(tmp_path)
    cases = [
        ("train-encoder", ds.path, "--out", ds.path, "--overwrite", "--steps", "1", "--backbone", "small"),
        ("train-encoder", ds.path, "--out", ds.path / "enc", "--steps", "1", "--backbone", "small"),
        ("build-index", ds.path, "--encoder", enc, "--out", enc, "--overwrite"),
        ("build-index", ds.path, "--encoder", enc, "--out", ds.path, "--overwrite"),
        ("export", tmp_path / "idx", "--out", tmp_path / "idx", "--overwrite"),
        ("export", tmp_path / "idx", "--out", tmp_path / "idx" / "encoder" / "pol"),
        ("export", tmp_path / "idx", "--out", tmp_path),
    ]
    for argv in cases:
        code, _, err = run(capsys, *argv)
        assert code == EXIT_USAGE, (argv, err)
        assert "the input" in err and "Traceback" not in err
    assert snapshot(tmp_path) == before


def test_train_encoder_checkpoint_dir_may_not_be_an_input(tmp_path, capsys):
    from tests.synthetic import make_dataset

    ds = make_dataset(tmp_path / "x.ckpt", episodes=1, frames=4)
    code, _, err = run(capsys, "train-encoder", ds.path, "--out", tmp_path / "x", "--steps", "1")
    assert code == EXIT_USAGE and "checkpoint directory" in err


# -- concurrency: lock, final rename ----------------------------------------------------------
def test_second_writer_fails_fast_while_first_holds_the_lock(tmp_path):
    out = tmp_path / "ds"
    with atomic_directory(out) as tmp:
        (tmp / "manifest.json").write_text("{}")
        lock = tmp_path / ".ds.lock"
        assert lock.read_text() == str(os.getpid())
        code = ("import sys; from holodex_cli.artifacts import atomic_directory\n"
                "from holodex_cli.errors import OutputBusyError\n"
                "try:\n    with atomic_directory(sys.argv[1]):\n        pass\n"
                "except OutputBusyError as e:\n    print(e); sys.exit(e.exit_code)\n")
        r = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True)
        assert r.returncode == EXIT_EXISTS, r.stderr
        assert f"another holodex process (pid {os.getpid()})" in r.stdout and "wait for it" in r.stdout
    assert (out / "manifest.json").exists() and not lock.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_lock_is_reentrant_in_one_process(tmp_path):
    with output_lock(tmp_path / "x"):
        with atomic_directory(tmp_path / "x") as tmp:
            (tmp / "f").write_text("1")
    assert (tmp_path / "x" / "f").read_text() == "1"


def test_two_threads_same_out_in_other_processes_are_refused(tmp_path, recs, capsys):
    """Two ingests at once to one --out: exactly one succeeds, the other exits 4."""
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "holodex_cli", "-q", "ingest", str(recs), "--out", str(out)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes == [0, EXIT_EXISTS], results
    assert (out / "manifest.json").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".ds.")]


def test_final_rename_refuses_an_artefact_that_appeared_meanwhile(tmp_path):
    out = tmp_path / "out"
    for overwrite in (False, True):
        with pytest.raises(OutputExistsError, match="appeared .*while this command ran"):
            with atomic_directory(out, overwrite=overwrite) as tmp:
                (tmp / "new").write_text("new")
                out.mkdir()
                (out / "theirs").write_text("theirs")
        assert snapshot(out) == {"theirs": b"theirs"}
        assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
        (out / "theirs").unlink()
        out.rmdir()


def test_overwrite_refuses_an_artefact_replaced_meanwhile(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text("old")
    with pytest.raises(OutputExistsError, match="changed while this command ran"):
        with atomic_directory(out, overwrite=True) as tmp:
            (tmp / "manifest.json").write_text("mine")
            other = tmp_path / "other"
            other.mkdir()
            (other / "manifest.json").write_text("theirs")
            os.rename(out, tmp_path / "gone")
            os.rename(other, out)
    assert (out / "manifest.json").read_text() == "theirs"
    with atomic_directory(out, overwrite=True) as tmp:  # unchanged meanwhile: replaced
        (tmp / "manifest.json").write_text("mine")
    assert (out / "manifest.json").read_text() == "mine"


def test_output_exists_is_still_a_file_exists_error(tmp_path):
    (tmp_path / "o").mkdir()
    with pytest.raises(FileExistsError):
        with atomic_directory(tmp_path / "o"):
            pass
    assert issubclass(OutputBusyError, OutputExistsError)


# -- stale partials --------------------------------------------------------------------------
def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_partials_of_dead_processes_are_removed_on_the_next_run(tmp_path, caplog):
    dead = _dead_pid()
    stale = tmp_path / f".ds.{dead}.abc123_x.partial"
    old = tmp_path / f".ds.{dead}.zz9.old"
    alive = tmp_path / f".ds.{os.getppid()}.abc.partial"
    legacy = tmp_path / ".ds.k2j3h4.partial"
    other = tmp_path / f".dsx.{dead}.abc.partial"
    for d in (stale, old, alive, legacy, other):
        (d / "sub").mkdir(parents=True)
        (d / "sub" / "big.bin").write_bytes(b"\0" * 100)
    with caplog.at_level("INFO", logger="holodex_cli.artifacts"):
        with atomic_directory(tmp_path / "ds") as tmp:
            assert tmp.name.startswith(f".ds.{os.getpid()}.") and tmp.name.endswith(".partial")
            (tmp / "manifest.json").write_text("{}")
    assert not stale.exists() and not old.exists()
    assert alive.exists() and legacy.exists() and other.exists()
    assert str(stale) in caplog.text and str(legacy) in caplog.text  # the one without a pid: named
    assert remove_stale_partials(tmp_path / "ds") == []


def test_killed_ingest_leaves_a_partial_that_the_next_run_removes(tmp_path, recs):
    dead = _dead_pid()
    partial = tmp_path / f".ds.{dead}.q1w2e3.partial"
    (partial / "images").mkdir(parents=True)
    r = subprocess.run([sys.executable, "-m", "holodex_cli", "-q", "ingest", str(recs), "--out",
                        str(tmp_path / "ds")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "recs"]


# -- impossible --out paths -----------------------------------------------------------------
def test_out_whose_parent_is_a_file_or_name_too_long(tmp_path, capsys, recs):
    (tmp_path / "file").write_text("x")
    code, _, err = run(capsys, "ingest", recs, "--out", tmp_path / "file" / "ds")
    assert code == EXIT_USAGE and "is a file, not a directory" in err
    code, _, err = run(capsys, "ingest", recs, "--out", tmp_path / ("n" * 250))
    assert code == EXIT_USAGE and "choose a shorter name" in err
    assert artifacts.NAME_MAX == 255


def test_out_must_name_a_directory_of_its_own(tmp_path, capsys, recs, monkeypatch):
    monkeypatch.chdir(recs)
    before = snapshot(tmp_path)
    for out in (".", "..", "/"):
        code, _, err = run(capsys, "ingest", recs / "ep_0.mcap", "--out", out, "--overwrite")
        assert code == EXIT_USAGE and ("name a new directory" in err or "the input" in err), (out, err)
    assert snapshot(tmp_path) == before


def test_an_old_artefact_moved_aside_by_a_killed_replace_is_restored(tmp_path, caplog):
    dead = _dead_pid()
    aside = tmp_path / f".ds.{dead}.k3j.old"
    (aside / "old").mkdir(parents=True)
    (aside / "old" / "manifest.json").write_text("the old one")
    with caplog.at_level("WARNING", logger="holodex_cli.artifacts"):
        with pytest.raises(OutputExistsError):  # it is back, so without --overwrite: exists
            with atomic_directory(tmp_path / "ds"):
                pass
    assert (tmp_path / "ds" / "manifest.json").read_text() == "the old one"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"] and "restored" in caplog.text


def test_unwritable_parent_is_a_usage_error(tmp_path, monkeypatch):
    def denied(out, lock):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(artifacts, "_acquire", denied)  # (the tests may run as root)
    with pytest.raises(UsageError, match="cannot create files in .*Permission denied.*choose a writable place"):
        with atomic_directory(tmp_path / "ro" / "ds"):
            pass
