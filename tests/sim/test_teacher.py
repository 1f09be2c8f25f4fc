"""The scripted teacher behind every recording: success on >= 90% of a fixed set of seeds."""

import pytest

from holodex_cli.sim.recorder import RecordConfig, record
from holodex_cli.sim.tasks.spin import SpinTask


def _small(task, episodes, seed):  # one tiny camera: the teacher, not the renderer, is on test
    return RecordConfig(task=task, episodes=episodes, seed=seed, image_size=16,
                        cameras=("cam_1",), depth_cameras=(), objects="all")


@pytest.mark.slow
@pytest.mark.parametrize("task,episodes", [("touch", 12), ("spin", 12)])
def test_teacher_succeeds_on_at_least_nine_in_ten(tmp_path, task, episodes):
    manifest = record(_small(task, episodes, 2024), tmp_path / task)
    assert manifest["success_rate"] >= 0.9, [e for e in manifest["episodes"] if not e["success"]]
    assert {e["object"] for e in manifest["episodes"]} == {o["name"] for o in manifest["objects"]}


def test_failed_episodes_are_kept_and_marked(tmp_path, monkeypatch):
    monkeypatch.setattr(SpinTask, "time_limit_s", 0.5)  # too short for any push
    manifest = record(_small("spin", 1, 0), tmp_path / "short")
    ep = manifest["episodes"][0]
    assert ep["success"] is False and ep["time_to_success_s"] is None
    assert (tmp_path / "short" / ep["file"]).stat().st_size > 0
    assert manifest["successes"] == 0 and manifest["success_rate"] == 0.0


def test_teacher_styles_differ_between_episodes_but_not_between_runs(tmp_path):
    import json

    from mcap.reader import make_reader

    def styles(path):
        out = []
        for f in sorted(path.glob("*.mcap")):
            with open(f, "rb") as fh:
                meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
            out.append(json.loads(meta["holodex.sim"]["teacher"]))
        return out

    record(_small("touch", 2, 9), tmp_path / "a")
    record(_small("touch", 2, 9), tmp_path / "b")
    a, b = styles(tmp_path / "a"), styles(tmp_path / "b")
    assert a == b and a[0] != a[1] and a[0]["speed"] != a[1]["speed"]
