"""The retrieval-quality diagnostic against hand-made poses, and the recorded object track."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from holodex_cli.sim import privileged
from holodex_cli.sim.retrieval_quality import RetrievalProbe
from holodex_cli.sim.tasks.spin import SpinTask

ORIGIN = 1_000_000_000_000


def _episode(index, start, stop, poses, t):
    meta = {"object": json.dumps({"name": "red-lever", "shape": "lever", "size": [0.04, 0.006, 0.01],
                                  "rgba": [1, 0, 0, 1], "split": "train"}),
            "stamp_origin_ns": str(ORIGIN),
            privileged.TRACK_KEY: privileged.encode_track(t, poses)}
    return SimpleNamespace(index=index, start=start, stop=stop, metadata={"holodex.sim": meta})


def _dataset():
    """Two demos of two frames each (at 0 s and 1 s): the handle at 0/10 deg, then 90/100 deg."""
    def pose(deg):
        return {"x": 0.0, "y": 0.05, "angle": math.radians(deg)}
    eps = [_episode(0, 0, 2, [pose(0), pose(10)], [0.0, 1.0]),
           _episode(1, 2, 4, [pose(90), pose(100)], [0.0, 1.0])]
    stamps = np.array([ORIGIN, ORIGIN + 10**9, ORIGIN, ORIGIN + 10**9], dtype=np.int64)
    return SimpleNamespace(episodes=eps, num_frames=4, timestamps=stamps)


def test_track_is_interpolated_at_each_rows_time():
    poses = privileged.dataset_poses(_dataset())
    assert [math.degrees(p["angle"]) for p in poses] == pytest.approx([0, 10, 90, 100], abs=1e-3)
    half = _dataset()
    half.timestamps = half.timestamps // 2 + ORIGIN // 2  # rows at 0 s and 0.5 s
    assert math.degrees(privileged.dataset_poses(half)[1]["angle"]) == pytest.approx(5.0, abs=1e-3)


def test_spin_pose_error_is_position_and_angle_modulo_symmetry():
    e = SpinTask.pose_error({"x": 0, "y": 0, "angle": math.radians(350)},
                            {"x": 0.003, "y": 0.004, "angle": math.radians(10)})
    assert e["position_mm"] == pytest.approx(5.0) and e["angle_deg"] == pytest.approx(20.0)
    assert e["cost"] == pytest.approx(25.0)


def test_spin_pose_error_adds_how_differently_far_the_posts_are():
    a = {"x": 0, "y": 0, "angle": 0.0, "goal": math.radians(100)}
    same_way = {"x": 0, "y": 0, "angle": math.radians(30), "goal": math.radians(110)}  # 80 to go
    other_way = {"x": 0, "y": 0, "angle": 0.0, "goal": math.radians(-100)}
    e = SpinTask.pose_error(a, same_way)
    assert e["goal_deg"] == pytest.approx(20.0) and e["cost"] == pytest.approx(30.0 + 20.0)
    assert SpinTask.pose_error(a, other_way)["goal_deg"] == pytest.approx(200.0)
    assert "goal_deg" not in SpinTask.pose_error(a, {"x": 0, "y": 0, "angle": 0.0})  # an old track


def test_probe_reports_the_retrieved_frames_error_next_to_the_best_frames():
    probe = RetrievalProbe(SpinTask(), _dataset())
    live = {"x": 0.0, "y": 0.05, "angle": math.radians(95)}
    probe.start_episode()
    probe.observe(live, None, [{"dataset_row": 0}])  # retrieved the 0 deg frame: 95 deg off
    probe.observe(live, None, [{"dataset_row": 3}])  # then the 100 deg frame: 5 deg off
    probe.end_episode()
    s = probe.summary()
    assert s["episodes"] == 1 and s["database_rows"] == 4
    assert s["policy"]["first_tick"]["angle_deg"] == pytest.approx(95.0)
    assert s["policy"]["mean"]["angle_deg"] == pytest.approx(50.0)
    assert s["best_demo"]["first_tick"]["angle_deg"] == pytest.approx(5.0)  # 90 or 100 deg
    assert s["policy"]["first_tick"]["position_mm"] == pytest.approx(0.0)


def test_probe_ignores_policies_without_dataset_rows_and_datasets_without_tracks():
    probe = RetrievalProbe(SpinTask(), _dataset())
    probe.start_episode()
    probe.observe({"x": 0, "y": 0, "angle": 0}, None, [{"policy": "random"}])
    probe.end_episode()
    assert probe.summary() is None
    bare = SimpleNamespace(episodes=[SimpleNamespace(index=0, start=0, stop=1, metadata={})],
                           num_frames=1, timestamps=np.zeros(1, np.int64))
    assert RetrievalProbe(SpinTask(), bare).rows.size == 0


def test_recorded_spin_demo_carries_its_object_track(tmp_path):
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.io.ingest import IngestConfig, ingest
    from holodex_cli.sim.recorder import RecordConfig, record

    manifest = record(RecordConfig(task="spin", episodes=1, seed=3, image_size=32,
                                   cameras=("cam_2",), depth_cameras=()), tmp_path / "rec")
    ingest([tmp_path / "rec"], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    poses = privileged.dataset_poses(ds)
    assert all(p is not None for p in poses)
    meta = ds.episodes[0].metadata["holodex.sim"]
    start = json.loads(meta["object_pose"])
    assert poses[0]["angle"] == pytest.approx(start["angle"], abs=1e-3)  # before any push
    # the demo ends with its handle held at the post, which the track carries too
    assert manifest["episodes"][0]["success"]
    assert poses[-1]["goal"] == pytest.approx(start["goal"], abs=1e-3)
    assert abs(poses[-1]["goal"] - poses[-1]["angle"]) <= math.radians(20) + 1e-3
    # the task a policy is scored on defaults to the one its demos were recorded on
    from holodex_cli.sim.evaluate import recorded_task

    bundle_like = SimpleNamespace(bundle=SimpleNamespace(manifest={
        "source": {"dataset": {"path": str(tmp_path / "ds")}}}))
    assert recorded_task(bundle_like) == "spin" and recorded_task(object(), tmp_path / "ds") == "spin"
    assert recorded_task(object()) is None and recorded_task(object(), tmp_path / "nope") is None
