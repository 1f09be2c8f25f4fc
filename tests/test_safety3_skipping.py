"""Multi-recording ingest skips an unusable episode the same way whatever the fault (other joints,
another image size, an image that changes size), keeps the rest and reports the episode in the
manifest; only when every episode is unusable is it an error (issue 11)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tests.io.recordings as recordings
from holodex_cli.cli import main
from holodex_cli.errors import EXIT_INPUT
from holodex_cli.io.dataset import Dataset
from holodex_cli.io.ingest import IngestConfig, ingest
from tests.io.recordings import Cam, Spec, frame_number, write_recording

JOINTS_16 = [f"joint_{i}" for i in range(16)]
JOINTS_17 = JOINTS_16 + ["joint_16"]


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def manifest(path):
    return json.loads((path / "manifest.json").read_text())


def test_an_episode_with_17_joints_among_16_is_skipped_and_reported(tmp_path, capsys):
    a = write_recording(tmp_path / "a.mcap", Spec(duration=1.0, joints=JOINTS_16))
    b = write_recording(tmp_path / "b.mcap", Spec(duration=1.0, joints=JOINTS_17))
    c = write_recording(tmp_path / "c.mcap", Spec(duration=0.6, joints=JOINTS_16))
    reason = ("topic /joint_states has 17 joints, the dataset has 16 (not in the dataset: joint_16); "
              "all episodes (and the command topic) need the same joints")
    code, out, err = run(capsys, "ingest", a, b, c, "--out", tmp_path / "ds")
    assert code == 0 and out.startswith("ingested 2 episodes")
    assert f"skipped {b}: {reason}" in " ".join(err.split())
    ds = Dataset.open(tmp_path / "ds")
    assert [e.name for e in ds.episodes] == ["a", "c"] and ds.joint_names == JOINTS_16
    m = manifest(tmp_path / "ds")
    assert m["skipped_episodes"] == [{"source": str(b), "reason": reason}]
    assert [s["status"] for s in m["sources"]] == ["ingested", f"skipped: {reason}", "ingested"]


def test_an_episode_of_another_image_size_is_skipped_without_size_and_kept_with_it(tmp_path, capsys):
    a = write_recording(tmp_path / "a.mcap", Spec(cams=[Cam(width=32, height=24)], duration=0.6))
    b = write_recording(tmp_path / "b.mcap", Spec(cams=[Cam(width=40, height=30)], duration=0.6))
    c = write_recording(tmp_path / "c.mcap", Spec(cams=[Cam(width=32, height=24)], duration=0.6))
    code, out, err = run(capsys, "ingest", a, b, c, "--out", tmp_path / "ds", "--json")
    reason = ("camera cam_1 is 40x30 here but 32x24 in the first recording; pass `size` S to store "
              "every episode at S x S")
    assert code == 0 and json.loads(out)["skipped_episodes"] == [{"source": str(b), "reason": reason}]
    assert manifest(tmp_path / "ds")["skipped_episodes"] == [{"source": str(b), "reason": reason}]
    assert [e.name for e in Dataset.open(tmp_path / "ds").episodes] == ["a", "c"]
    code, out, err = run(capsys, "ingest", a, b, c, "--out", tmp_path / "ds16", "--size", "16", "--json")
    assert code == 0 and json.loads(out)["skipped_episodes"] == [] and json.loads(out)["num_episodes"] == 3
    assert Dataset.open(tmp_path / "ds16").images("cam_1").shape == (12, 16, 16, 3)


@pytest.fixture
def resized_midway(monkeypatch):
    """Recordings written inside ``with resized_midway():`` switch cam_1 to 40x30 from frame 3 on."""
    import contextlib

    orig = recordings._compressed_payload

    def patched(i, cam):
        if i >= 3:
            cam = recordings.Cam(**{**cam.__dict__, "width": 40, "height": 30})
        return orig(i, cam)

    @contextlib.contextmanager
    def active():
        with monkeypatch.context() as m:
            m.setattr(recordings, "_compressed_payload", patched)
            yield

    return active


def test_an_image_that_changes_size_mid_recording_drops_those_frames_unless_resized(tmp_path, capsys,
                                                                                    resized_midway):
    """Frames of another size than the camera's are dropped and counted like corrupt ones (issue
    29: they used to abort the whole recording); the rest of the episode is kept."""
    a = write_recording(tmp_path / "a.mcap", Spec(duration=1.0))
    with resized_midway():
        b = write_recording(tmp_path / "b.mcap", Spec(duration=1.0))
    ingest([a], tmp_path / "ref", IngestConfig())
    ref = Dataset.open(tmp_path / "ref")
    s = ingest([a, b], tmp_path / "ds", IngestConfig())
    assert s["num_episodes"] == 2 and s["skipped_episodes"] == []
    assert s["dropped_ticks"].get("odd-sized image:cam_1", 0) > 0, s["dropped_ticks"]
    ds = Dataset.open(tmp_path / "ds")
    assert [e.name for e in ds.episodes] == ["a", "b"]
    first = ds.episodes[0]
    np.testing.assert_array_equal(ds.images("cam_1")[:first.length], ref.images("cam_1"))
    assert 0 < ds.episodes[1].length < first.length  # b keeps its frames before the change
    assert not [p.name for p in (tmp_path / "ds").rglob("*") if "spill" in p.name or "partial" in p.name]
    # with --size a size change is no fault: every frame is resized anyway
    s = ingest([a, b], tmp_path / "sized", IngestConfig(size=16))
    assert s["num_episodes"] == 2 and s["skipped_episodes"] == []
    ds = Dataset.open(tmp_path / "sized")
    assert ds.images("cam_1").shape == (12, 16, 16, 3)
    # said once, with the way out
    code, out, err = run(capsys, "ingest", b, "--out", tmp_path / "alone")
    assert code == 0 and "40x30 where the camera's are 32x24" in " ".join(err.split())


def test_a_crop_that_still_fits_the_new_size_is_no_fault(tmp_path, resized_midway):
    with resized_midway():
        b = write_recording(tmp_path / "b.mcap", Spec(duration=1.0))
    s = ingest([b], tmp_path / "ds", IngestConfig(crop={"cam_1": (0, 0, 16, 12)}))
    assert s["num_episodes"] == 1 and Dataset.open(tmp_path / "ds").images("cam_1").shape == (6, 12, 16, 3)
    assert [frame_number(im) for im in Dataset.open(tmp_path / "ds").images("cam_1")][:2] == [0, 2]
