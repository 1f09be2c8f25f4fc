"""LeRobot v3 datasets both ways, through the lerobot package itself (skipped without it).

holodex -> LeRobot -> holodex keeps frames (exactly with --images, within the codec's error
with --video), states, episodes, timestamps and the task; the export opens with lerobot's own
LeRobotDataset, whose first/last frames match; a LeRobot dataset that holodex did not write is
ingested with the camera/state chosen like topics and resampled to --hz.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("lerobot")
os.environ["HF_HUB_OFFLINE"] = "1"  # nothing here may reach the hub
os.environ["HF_DATASETS_OFFLINE"] = "1"

from holodex_cli.cli import main  # noqa: E402
from holodex_cli.io.dataset import Dataset  # noqa: E402
from tests.synthetic import make_dataset  # noqa: E402

pytestmark = pytest.mark.timeout(300)


def run(argv, capsys):
    try:
        main([*map(str, argv)])
        code = 0
    except SystemExit as e:
        code = e.code or 0
    out = capsys.readouterr()
    return code, " ".join(out.out.split()), " ".join(out.err.split())


def lerobot_dataset(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/test", root=root, video_backend="pyav")


def chw_to_hwc(t):
    return np.clip(np.rint(t.numpy() * 255), 0, 255).astype(np.uint8).transpose(1, 2, 0)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("src") / "ds", episodes=3, frames=12,
                        cameras=("cam_1", "wrist"), size=32, state_dim=6, skip=2)


def test_round_trip_with_images_is_exact(tmp_path, capsys, source):
    code, out, err = run(["export-dataset", source.path, "--format", "lerobot", "--images",
                          "--task", "stack the cubes", "--out", tmp_path / "lr"], capsys)
    assert code == 0, err
    assert "3 episodes, 36 frames at 5 fps" in out
    code, out, err = run(["ingest", tmp_path / "lr", "--out", tmp_path / "back", "--skip", "2"], capsys)
    assert code == 0, err
    back = Dataset.open(tmp_path / "back")
    assert back.cameras == ["cam_1", "wrist"] and back.joint_names == source.joint_names
    assert [(e.name, e.start, e.stop) for e in back.episodes] == \
        [(e.name, e.start, e.stop) for e in source.episodes]
    assert np.array_equal(back.states, source.states)
    assert np.array_equal(back.timestamps, source.timestamps)  # episode starts from meta/holodex.json
    for cam in source.cameras:
        assert np.array_equal(back.images(cam), source.images(cam))
    assert {e.metadata["lerobot"]["task"] for e in back.episodes} == {"stack the cubes"}


def test_round_trip_with_video_is_within_codec_error(tmp_path, capsys, source):
    code, _, err = run(["export-dataset", source.path, "--format", "lerobot", "--out", tmp_path / "lr"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "lr" / "videos").iterdir()) == \
        ["observation.images.cam_1", "observation.images.wrist"]
    assert not (tmp_path / "lr" / "images").exists()
    code, _, err = run(["ingest", tmp_path / "lr", "--out", tmp_path / "back"], capsys)
    assert code == 0, err
    back = Dataset.open(tmp_path / "back")
    assert [(e.start, e.stop) for e in back.episodes] == [(e.start, e.stop) for e in source.episodes]
    assert np.array_equal(back.states, source.states)
    got, want = back.images("cam_1").astype(np.int16), source.images("cam_1").astype(np.int16)
    err_per_frame = np.abs(got - want).reshape(len(got), -1).mean(axis=1)
    assert err_per_frame.max() < 6.0, err_per_frame  # H.264 at lerobot's crf 30, 32x32
    # and each frame is closest to its own source frame (no shift along the timeline)
    for ep in source.episodes:
        rows = ep.rows
        d = np.abs(got[rows][:, None].astype(np.float32) - want[rows][None]).mean(axis=(2, 3, 4))
        assert (np.diag(d) <= d.min(axis=1) + 1e-6).all()


def test_lerobot_opens_the_export_and_its_first_and_last_frames_match(tmp_path, capsys, source):
    code, _, err = run(["export-dataset", source.path, "--format", "lerobot", "--images", "--action", "both",
                        "--out", tmp_path / "lr"], capsys)
    assert code == 0, err
    lr = lerobot_dataset(tmp_path / "lr")
    assert lr.fps == 5 and lr.num_episodes == 3 and len(lr) == source.num_frames
    assert lr.meta.info["codebase_version"].startswith("v3")
    assert lr.features["observation.state"]["names"] == source.joint_names
    assert set(lr.meta.camera_keys) == {"observation.images.cam_1", "observation.images.wrist"}
    for ep in source.episodes:
        meta = lr.meta.episodes[ep.index]
        assert (meta["dataset_from_index"], meta["dataset_to_index"]) == (ep.start, ep.stop)
        assert meta["tasks"] == [source.path.name]
    for row in (0, source.num_frames - 1):
        item = lr[row]
        ep = source.episodes[int(source.episode_index[row])]
        assert int(item["episode_index"]) == ep.index and int(item["frame_index"]) == row - ep.start
        assert float(item["timestamp"]) == pytest.approx((row - ep.start) / 5, abs=1e-6)
        assert np.array_equal(chw_to_hwc(item["observation.images.cam_1"]), source.images("cam_1")[row])
        assert np.array_equal(chw_to_hwc(item["observation.images.wrist"]), source.images("wrist")[row])
        assert np.array_equal(item["observation.state"].numpy(), source.states[row])
        nxt = min(row + 1, ep.stop - 1)
        ahead = min(row + 2, ep.stop - 1)  # the dataset's skip (2)
        assert np.array_equal(item["action"].numpy(), source.states[nxt])
        assert np.allclose(item["action.delta"].numpy(), source.states[ahead] - source.states[row])
        assert item["task"] == source.path.name
    holodex = json.loads((tmp_path / "lr" / "meta" / "holodex.json").read_text())
    assert holodex["action"] == "both" and holodex["episodes"][1]["start_ns"] == int(source.timestamps[12])


def test_video_export_opens_with_lerobot(tmp_path, capsys, source):
    code, _, err = run(["export-dataset", source.path, "--format", "lerobot", "--action", "delta",
                        "--skip", "1", "--out", tmp_path / "lr"], capsys)
    assert code == 0, err
    lr = lerobot_dataset(tmp_path / "lr")
    assert lr.meta.video_keys == ["observation.images.cam_1", "observation.images.wrist"]
    last = source.num_frames - 1
    for row in (0, last):
        item = lr[row]
        got = chw_to_hwc(item["observation.images.cam_1"]).astype(int)
        assert np.abs(got - source.images("cam_1")[row]).mean() < 6.0
        assert np.array_equal(item["observation.state"].numpy(), source.states[row])
    assert np.allclose(lr[0]["action"].numpy(), source.states[1] - source.states[0])
    assert np.allclose(lr[last]["action"].numpy(), 0)  # clamped at the episode's end


def test_fps_divisor_keeps_every_nth_tick(tmp_path, capsys, source):
    code, _, err = run(["export-dataset", source.path, "--format", "lerobot", "--images", "--fps", "1",
                        "--out", tmp_path / "lr"], capsys)
    assert code == 0, err  # 5 Hz -> 1 fps is a divisor: every 5th tick
    lr = lerobot_dataset(tmp_path / "lr")
    assert lr.fps == 1 and len(lr) == 3 * 3  # ticks 0, 5, 10 of each 12-frame episode
    code, _, err = run(["export-dataset", source.path, "--format", "lerobot", "--fps", "2",
                        "--out", tmp_path / "lr2"], capsys)
    assert code == 3 and "--fps 2 does not divide" in err and not (tmp_path / "lr2").exists()


def _foreign(root, fps=10, frames=20):
    """A LeRobot dataset as lerobot users record them (no meta/holodex.json): two state-like
    vectors, names as a dict, one camera."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    feats = {"observation.images.front": {"dtype": "image", "shape": (24, 32, 3),
                                          "names": ["height", "width", "channels"]},
             "observation.state": {"dtype": "float32", "shape": (3,), "names": {"motors": ["a", "b", "c"]}},
             "observation.environment_state": {"dtype": "float32", "shape": (2,), "names": None},
             "action": {"dtype": "float32", "shape": (3,), "names": ["a", "b", "c"]}}
    ds = LeRobotDataset.create("local/foreign", fps=fps, features=feats, root=root, use_videos=False)
    for e in range(2):
        for k in range(frames):
            img = np.full((24, 32, 3), 10 * e, np.uint8)
            img[0, 0] = (k, 255 - k, 7)  # the frame's number in its first pixel
            ds.add_frame({"observation.images.front": img,
                          "observation.state": np.array([k, -k, e], np.float32),
                          "observation.environment_state": np.zeros(2, np.float32),
                          "action": np.zeros(3, np.float32), "task": f"task {e}"})
        ds.save_episode(parallel_encoding=False)
    ds.finalize()
    return root


def test_foreign_dataset_state_chosen_like_topics_and_resampled(tmp_path, capsys):
    src = _foreign(tmp_path / "foreign")
    code, _, err = run(["ingest", src, "--out", tmp_path / "a"], capsys)
    assert code == 3 and "several joint state topics" in err and "--state" in err
    assert "observation.environment_state" in err and "observation.state" in err
    code, _, err = run(["ingest", src, "--state", "observation.state", "--hz", "5", "--out", tmp_path / "b"], capsys)
    assert code == 0, err
    ds = Dataset.open(tmp_path / "b")
    assert ds.cameras == ["front"] and ds.joint_names == ["a", "b", "c"]
    assert [e.length for e in ds.episodes] == [10, 10]  # 20 frames at 10 fps -> 10 ticks at 5 Hz
    assert ds.states[:3, 0].tolist() == [0, 2, 4]  # every other frame, exactly
    assert ds.images("front")[:3, 0, 0, 0].tolist() == [0, 2, 4]
    assert [e.metadata["lerobot"]["task"] for e in ds.episodes] == ["task 0", "task 1"]
    # the task comes along on the way back to LeRobot
    code, _, err = run(["export-dataset", tmp_path / "b", "--format", "lerobot", "--images",
                        "--out", tmp_path / "again"], capsys)
    assert code == 0, err
    assert lerobot_dataset(tmp_path / "again").meta.episodes[1]["tasks"] == ["task 1"]


def test_camera_option_names_a_feature(tmp_path, capsys):
    src = _foreign(tmp_path / "foreign", frames=6)
    code, _, err = run(["ingest", src, "--state", "observation.state", "--camera-topic",
                        "observation.images.front=top", "--out", tmp_path / "c"], capsys)
    assert code == 0, err
    assert Dataset.open(tmp_path / "c").cameras == ["top"]
    code, _, err = run(["ingest", src, "--state", "observation.state", "--camera-topic", "observation.images.nope",
                        "--out", tmp_path / "d"], capsys)
    assert code == 3 and "observation.images.nope" in err


def test_nothing_is_written_outside_out(tmp_path, capsys, source, monkeypatch):
    """The arrow cache lerobot's reader fills lives inside --out while the command runs."""
    home = tmp_path / "home"
    home.mkdir()
    import datasets.config

    before = {p for p in datasets.config.HF_DATASETS_CACHE.rglob("*")} if datasets.config.HF_DATASETS_CACHE.exists() else set()
    code, _, err = run(["export-dataset", source.path, "--format", "lerobot", "--images", "--out",
                        tmp_path / "lr"], capsys)
    assert code == 0, err
    code, _, err = run(["ingest", tmp_path / "lr", "--out", tmp_path / "back"], capsys)
    assert code == 0, err
    after = {p for p in datasets.config.HF_DATASETS_CACHE.rglob("*")} if datasets.config.HF_DATASETS_CACHE.exists() else set()
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["back", "home", "lr"]
    assert not [p for p in (tmp_path / "back").iterdir() if p.name.startswith(".")]
    assert not [p for p in (tmp_path / "lr").iterdir() if p.name.startswith(".")]


def test_command_actions_episodes_and_image_size(tmp_path):
    """``action="command"``: c[t+1], the commanded target in effect at the next frame (its own on
    the last); ``episodes`` exports only those; ``image_size`` resizes as the encoders do."""
    from holodex_cli.imageops import crop_resize
    from holodex_cli.io.lerobot_export import export_lerobot

    ds = make_dataset(tmp_path / "ds", episodes=3, frames=6, cameras=("cam_1",), size=32, commands=True)
    summary = export_lerobot(ds.path, tmp_path / "lr", video=False, action="command", episodes=[0, 2],
                             image_size=16)
    assert summary["episodes"] == 2 and summary["frames"] == 12
    lr = lerobot_dataset(tmp_path / "lr")
    for i, ep in enumerate((0, 2)):
        rows = ds.rows([ep])
        c = np.asarray(ds.commands[rows])
        want = c[np.minimum(np.arange(len(c)) + 1, len(c) - 1)]
        got = np.stack([lr[i * 6 + j]["action"].numpy() for j in range(6)])
        np.testing.assert_allclose(got, want, atol=1e-6)
        frame = chw_to_hwc(lr[i * 6]["observation.images.cam_1"])
        np.testing.assert_array_equal(frame, crop_resize(np.array(ds.images("cam_1")[rows[:1]]), size=16)[0])


def test_the_default_action_is_the_command_where_the_dataset_has_one(tmp_path, capsys):
    """``--action auto`` (the default): c[t+1] for a dataset ingested with a command topic, the
    next frame's state for one without; meta/holodex.json and the summary name what was written."""
    with_commands = make_dataset(tmp_path / "c", episodes=1, frames=5, cameras=("cam_1",), size=16,
                                 commands=True)
    without = make_dataset(tmp_path / "s", episodes=1, frames=5, cameras=("cam_1",), size=16)
    for ds, want_mode, values in ((with_commands, "command", with_commands.commands),
                                  (without, "next", without.states)):
        out = tmp_path / f"lr_{want_mode}"
        code, stdout, err = run(["export-dataset", ds.path, "--format", "lerobot", "--images",
                                 "--out", out], capsys)
        assert code == 0, err
        assert f"action: {want_mode}" in stdout
        assert json.loads((out / "meta" / "holodex.json").read_text())["action"] == want_mode
        lr = lerobot_dataset(out)
        v = np.asarray(values)
        want = v[np.minimum(np.arange(5) + 1, 4)]
        np.testing.assert_allclose(np.stack([lr[j]["action"].numpy() for j in range(5)]), want, atol=1e-6)
