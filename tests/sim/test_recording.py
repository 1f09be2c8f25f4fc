import json

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from holodex_cli.artefact_kinds import SIM_RECORDING
from holodex_cli.errors import OutputExistsError, UsageError
from holodex_cli.sim import rosbag
from holodex_cli.sim.recorder import EPOCH_NS, METADATA_NAME, RecordConfig, record
from holodex_cli.sim.world import JOINT_NAMES


def _read(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        messages = [(ch.topic, sch.name, msg.log_time, dec)
                    for sch, ch, msg, dec in reader.iter_decoded_messages(log_time_order=False)]
    return header, metadata, messages


def _stamp(dec):
    return dec.header.stamp.sec * 1_000_000_000 + dec.header.stamp.nanosec


def test_directory_manifest_and_files(touch_recording):
    out, manifest = touch_recording
    again = SIM_RECORDING.read_manifest(out)
    assert again["num_episodes"] == 2 and len(again["episodes"]) == 2
    assert again["config"]["task"] == "touch" and again["joint_names"] == JOINT_NAMES
    assert sorted(p.name for p in out.glob("*.mcap")) == ["episode_0000.mcap", "episode_0001.mcap"]
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_topics_schemas_and_metadata(touch_recording):
    out, manifest = touch_recording
    header, metadata, messages = _read(out / "episode_0001.mcap")
    assert header.profile == "ros2"
    types = {topic: schema for topic, schema, _, _ in messages}
    assert types == {
        "/allegro_hand/joint_states": "sensor_msgs/msg/JointState",
        "/allegro_hand/commanded_joint_states": "sensor_msgs/msg/JointState",
        "/cam_1/color/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/cam_2/color/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/cam_3/color/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/cam_1/aligned_depth_to_color/image_raw": "sensor_msgs/msg/Image",
    }
    meta = metadata[METADATA_NAME]
    assert meta["task"] == "touch" and meta["seed"] == "11" and meta["episode"] == "1"
    assert meta["success"] in ("true", "false")
    assert meta["success"] == ("true" if manifest["episodes"][1]["success"] else "false")
    assert json.loads(meta["object"])["name"] == manifest["episodes"][1]["object"]
    assert set(json.loads(meta["teacher"])) >= {"speed", "noise_rad", "hesitation_prob"}
    js = [d for t, _, _, d in messages if t == rosbag.JOINT_STATES]
    assert list(js[0].name) == JOINT_NAMES
    assert all(len(m.position) == len(m.velocity) == len(m.effort) == 16 for m in js)
    img = next(d for t, _, _, d in messages if t == "/cam_2/color/image_raw/compressed")
    assert img.format == "jpeg" and bytes(img.data[:2]) == b"\xff\xd8"
    rgb = cv2.imdecode(np.frombuffer(bytes(img.data), np.uint8), cv2.IMREAD_COLOR)
    assert rgb.shape == (32, 32, 3)
    depth = next(d for t, _, _, d in messages if t == rosbag.depth_topic("cam_1"))
    assert (depth.encoding, depth.height, depth.width, depth.step) == ("16UC1", 32, 32, 64)
    mm = np.frombuffer(bytes(depth.data), "<u2")
    assert 100 < np.median(mm) < 1500  # the scene is 0.1 - 1.5 m from the camera, in millimetres


def test_timestamps_rates_jitter_and_receive_order(touch_recording):
    out, _ = touch_recording
    _, metadata, messages = _read(out / "episode_0000.mcap")
    log_times = [lt for _, _, lt, _ in messages]
    assert log_times == sorted(log_times)  # written in receive order, as rosbag2 does
    duration = float(metadata[METADATA_NAME]["duration_s"])
    for topic, _, log_time, dec in messages:
        lag = log_time - _stamp(dec)
        assert 0 < lag < 30_000_000, topic  # received shortly after it was acquired
        assert _stamp(dec) >= EPOCH_NS - 5_000_000  # sim time on a fixed epoch
    stamps = lambda topic: np.array([_stamp(d) for t, _, _, d in messages if t == topic])
    js = np.diff(stamps(rosbag.JOINT_STATES)) / 1e9
    assert abs(np.median(js) - 0.01) < 2e-4 and 0 < js.std() < 1e-3  # 100 Hz, sub-ms jitter
    assert len(js) + 1 == pytest.approx(duration * 100, abs=2)
    for cam in ("cam_1", "cam_2", "cam_3"):
        dt = np.diff(stamps(rosbag.color_topic(cam))) / 1e9
        assert abs(np.median(dt) - 1 / 30) < 2e-3
        regular = dt[dt < 0.05]
        assert 2e-4 < regular.std() < 4e-3  # ~1 ms jitter
        assert np.all(dt > 0.02) and np.all(dt < 0.11)  # gaps are at most a few lost frames


def test_frames_are_dropped_at_the_configured_rate(tmp_path):
    cfg = RecordConfig(task="touch", episodes=1, seed=2, image_size=16, cameras=("cam_1",),
                       depth_cameras=(), drop_probability=0.25)
    manifest = record(cfg, tmp_path / "drops")
    _, _, messages = _read(tmp_path / "drops" / "episode_0000.mcap")
    stamps = np.array([_stamp(d) for t, _, _, d in messages if t == rosbag.color_topic("cam_1")])
    gaps = np.diff(stamps) / 1e9
    expected = manifest["episodes"][0]["duration_s"] * 30
    assert 0.6 * expected < len(stamps) < 0.9 * expected
    assert (gaps > 0.05).sum() > 3  # missing frames show as double periods
    assert manifest["episodes"][0]["dropped_frames"] > 3


def test_same_seed_same_messages_other_seed_different(tmp_path, touch_recording):
    out, _ = touch_recording
    record(RecordConfig(task="touch", episodes=2, seed=11, image_size=32), tmp_path / "again")
    record(RecordConfig(task="touch", episodes=1, seed=12, image_size=32), tmp_path / "other")

    def raw(path):
        with open(path, "rb") as f:
            return [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages()]

    for name in ("episode_0000.mcap", "episode_0001.mcap"):
        assert raw(out / name) == raw(tmp_path / "again" / name)
    assert raw(out / "episode_0000.mcap") != raw(tmp_path / "other" / "episode_0000.mcap")


def test_recorded_joint_states_respect_the_limits(touch_recording):
    from holodex_cli.sim.hand_mjcf import JOINT_LIMITS

    out, _ = touch_recording
    for path in out.glob("*.mcap"):
        _, _, messages = _read(path)
        for topic in (rosbag.JOINT_STATES, rosbag.COMMANDED):
            q = np.array([d.position for t, _, _, d in messages if t == topic])
            assert np.all(q >= JOINT_LIMITS[:, 0] - 0.02) and np.all(q <= JOINT_LIMITS[:, 1] + 0.02)


def test_fast_encoders_match_mcap_ros2():
    from mcap_ros2._dynamic import serialize_dynamic

    from holodex_cli.io.ros2_schemas import SCHEMAS, header

    generic = {name: serialize_dynamic(name, text)[name] for name, text in SCHEMAS.items()}
    rng = np.random.default_rng(0)
    for frame in ("", "a", "base_link", "cam_1_color_optical_frame"):
        for n, empty in ((16, False), (3, True), (0, False)):
            msg = {"header": header(1_700_000_000_123_456_789, frame),
                   "name": JOINT_NAMES[:n], "position": list(rng.normal(size=n)),
                   "velocity": [] if empty else list(rng.normal(size=n)),
                   "effort": list(rng.normal(size=n))}
            for _ in range(2):  # the second call uses the cached name block
                assert rosbag.encode_joint_state(msg) == generic["sensor_msgs/msg/JointState"](msg)
        for size in (0, 1, 5, 1001):
            data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
            msg = {"header": header(42, frame), "format": "jpeg"[:size % 5], "data": data}
            assert (rosbag.encode_compressed_image(msg)
                    == generic["sensor_msgs/msg/CompressedImage"](msg))
            msg = {"header": header(7, frame), "height": 1, "width": size, "encoding": "16UC1"[:size % 6],
                   "is_bigendian": size % 2, "step": 2 * size, "data": data}
            assert rosbag.encode_image(msg) == generic["sensor_msgs/msg/Image"](msg)


def test_bad_record_options(tmp_path):
    with pytest.raises(UsageError, match="unknown task 'cook'"):
        record(RecordConfig(task="cook", episodes=1), tmp_path / "x")
    with pytest.raises(UsageError, match=r"`image_size` must be within 16\.\.512"):
        record(RecordConfig(task="touch", episodes=1, image_size=8), tmp_path / "x")
    with pytest.raises(UsageError, match="unknown camera"):
        record(RecordConfig(task="touch", episodes=1, cameras=("cam_7",)), tmp_path / "x")
    with pytest.raises(UsageError, match="has no object 'spoon'"):
        record(RecordConfig(task="touch", episodes=1, objects="spoon"), tmp_path / "x")
    (tmp_path / "exists").mkdir()
    with pytest.raises(OutputExistsError):
        record(RecordConfig(task="touch", episodes=1, image_size=16), tmp_path / "exists")
    assert not (tmp_path / "x").exists()


def test_recorded_episodes_ingest_cleanly(tmp_path, touch_recording):
    ingest_mod = pytest.importorskip("holodex_cli.io.ingest")
    from holodex_cli.io.dataset import Dataset

    out, manifest = touch_recording
    summary = ingest_mod.ingest([out], tmp_path / "ds", ingest_mod.IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert summary["num_episodes"] == 2 and len(ds.episodes) == 2
    assert sorted(ds.cameras) == ["cam_1", "cam_2", "cam_3"]
    assert ds.joint_names == JOINT_NAMES and ds.images("cam_1").shape[1:] == (32, 32, 3)
    assert ds.depth("cam_1") is not None
    assert summary["topics"]["state"] == rosbag.JOINT_STATES
    # ~5 Hz ticks over each episode's duration
    for ep, rec in zip(ds.episodes, manifest["episodes"]):
        assert abs(ep.length - rec["duration_s"] * 5) <= 3
