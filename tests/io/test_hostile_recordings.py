"""Bad recordings that used to slip through ingest/inspect (issue 29, item 4), each written from
its description: a clear line naming the file and what is wrong, and the bad part dropped and
reported (or the recording refused) instead of a traceback or a silently wrong dataset.

The recordings are built in code (tests/io/recordings.py): frame ``i`` of a camera shows the
number ``i`` and joint ``j`` at true time t reads ``joint_value(j, t)``, so every stored row can
be checked for a frame and a state from the same moment.
"""

from __future__ import annotations

import json
import logging
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from holodex_cli.artifacts import seal_manifest, sha256_file
from holodex_cli.errors import EXIT_INPUT, InputError
from holodex_cli.io.dataset import Dataset
from holodex_cli.io.ingest import IngestConfig, ingest
from tests.io.recordings import (JOINTS, T0, Cam, Spec, frame_number, joint_value, rewrite,
                                 run_cli, write_recording)

S = 1_000_000_000
CAM = "/cam_1/color/image_raw/compressed"
CAM2 = "/cam_2/color/image_raw/compressed"
STATE = "/joint_states"



def _ingest(path, out, caplog, **cfg):
    with caplog.at_level(logging.WARNING):
        summary = ingest([path], out, IngestConfig(**cfg))
    ds = Dataset.open(out)
    return ds, summary, ds.episodes[0].stats, " ".join(caplog.text.split())


def expected_states(t_s):
    return np.stack([joint_value(j, np.asarray(t_s)) for j in range(len(JOINTS))], axis=1)


def assert_paired(ds, rate=10.0):
    """Every row holds a state of one true moment, and the latest frame at or before it."""
    t_state = ds.states[:, 0] / 0.1  # joint 0 reads 0.1 * t
    np.testing.assert_allclose(ds.states, expected_states(t_state), atol=1e-6)  # no mix of two moments
    t_frame = np.array([frame_number(im) for im in ds.images("cam_1")]) / rate
    assert (t_state - t_frame >= -1e-6).all() and (t_state - t_frame <= 1 / rate + 1e-6).all(), \
        (t_state, t_frame)


@pytest.fixture
def clean(tmp_path):
    spec = Spec(cams=[Cam(CAM, rate=10)], duration=3.0)  # 16 ticks at 5 Hz; log time = true stamp
    return write_recording(tmp_path / "clean.mcap", spec)


# -- 1. a JointState without names ------------------------------------------------------------
@pytest.mark.parametrize("state_json", [False, True])
def test_joint_states_without_names_get_positional_names(tmp_path, caplog, state_json):
    path = write_recording(tmp_path / "nameless.mcap", Spec(cams=[Cam(CAM)], duration=1.0,
                                                            state_names=False, state_json=state_json))
    ds, _, _, log = _ingest(path, tmp_path / "ds", caplog)
    assert ds.joint_names == ["j0", "j1", "j2", "j3"] and ds.num_frames == 6
    np.testing.assert_allclose(ds.states, expected_states((ds.timestamps - T0) / S), atol=1e-6)
    assert f"{path}: {STATE}: the joint states carry no joint names" in log
    assert "names the 4 joints j0, j1, j2, j3 in message order" in log


# -- 2. a clock reset ---------------------------------------------------------------------------
@pytest.mark.parametrize("back", [S // 2, 5 * S, 100 * S])
def test_a_recorder_clock_reset_keeps_the_part_before_it(tmp_path, clean, caplog, back):
    # the machine's clock goes back at true time 1.5 s: stamps and log times alike
    def reset(topic, i, stamp, log_time):
        d = back if stamp - T0 >= 1.5 * S else 0
        return [(stamp - d, log_time - d)]

    bad = rewrite(clean, tmp_path / "reset.mcap", reset)
    ds, summary, stats, log = _ingest(bad, tmp_path / "ds", caplog)
    assert_paired(ds)
    assert ds.num_frames == 8 and ds.timestamps.tolist() == (T0 + np.arange(8) * S // 5).tolist()
    assert stats["dropped_messages"] == {f"after a clock reset {STATE}": 151, f"after a clock reset {CAM}": 16}
    assert summary["dropped_messages"] == stats["dropped_messages"]
    assert f"{bad}: {STATE} (header.stamp): the time jumps back" in log
    assert "at message 150 (+1.49 s into the stream) and does not come back: a clock reset; the 151 " \
           "message(s) from there on are dropped (the part before it is kept)" in log
    assert "a clock reset" in stats["clock"][STATE]
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert manifest["dropped_messages"] == stats["dropped_messages"]


def test_header_stamps_reset_by_less_than_a_second_fall_back_to_log_time(tmp_path, clean, caplog):
    def reset(topic, i, stamp, log_time):  # the sensors' clock goes back 0.5 s; the recorder's is fine
        return [(stamp - (S // 2 if stamp - T0 >= 1.5 * S else 0), log_time)]

    bad = rewrite(clean, tmp_path / "reset.mcap", reset)
    ds, _, stats, log = _ingest(bad, tmp_path / "ds", caplog)
    assert_paired(ds)
    assert ds.num_frames == 16 and stats["dropped_messages"] == {}  # log time is right: nothing lost
    np.testing.assert_allclose(ds.states, expected_states((ds.timestamps - T0) / S), atol=1e-6)
    for topic in (STATE, CAM):
        assert stats["time_source"][topic].startswith(
            "log_time (header.stamp implausible: header.stamp jumps back 0.5 s at log time +1.5 s")
    assert f"{bad}: {STATE}: header.stamp jumps back 0.5 s" in log and "using log_time" in log
    # the user insists on the stamps: the part after the reset is dropped, and said so
    forced, _, stats, log = _ingest(bad, tmp_path / "forced", caplog, time_source="header")
    assert_paired(forced)
    assert forced.num_frames == 8 and stats["dropped_messages"][f"after a clock reset {STATE}"] == 151


# -- 3. a back-dated burst ----------------------------------------------------------------------
def test_a_back_dated_burst_is_dropped(tmp_path, clean, caplog):
    def burst(topic, i, stamp, log_time):  # 30 joint states (1.5 s .. 1.79 s) dated 0.5 s early
        d = S // 2 if topic == STATE and 150 <= i < 180 else 0
        return [(stamp - d, log_time - d)]

    bad = rewrite(clean, tmp_path / "burst.mcap", burst)
    ds, summary, stats, log = _ingest(bad, tmp_path / "ds", caplog)
    assert_paired(ds)
    np.testing.assert_allclose(ds.states, expected_states((ds.timestamps - T0) / S), atol=1e-6)
    assert stats["dropped_messages"] == {f"back-dated {STATE}": 30}
    # the hole the burst leaves (1.49 s .. 1.8 s) is too wide to interpolate across: its tick goes
    assert stats["dropped"] == {"state gap": 1} and ds.num_frames == 15
    assert int(T0 + 1.6 * S) not in ds.timestamps.tolist()
    assert (f"{bad}: {STATE} (header.stamp): 30 message(s) in 1 burst(s) are back-dated (their times "
            f"fall behind the messages before them, then come back) and are dropped") in log
    assert summary["dropped_messages"] == {f"back-dated {STATE}": 30}


def test_back_dated_stamps_with_a_sane_log_time_use_the_log_time(tmp_path, clean, caplog):
    def burst(topic, i, stamp, log_time):  # stamped 0.99 s early (the old check wanted > 1 s)
        return [(stamp - (S if topic == STATE and 150 <= i < 180 else 0), log_time)]

    bad = rewrite(clean, tmp_path / "burst.mcap", burst)
    ds, _, stats, log = _ingest(bad, tmp_path / "ds", caplog)
    assert_paired(ds)
    assert ds.num_frames == 16 and stats["dropped_messages"] == {}
    assert "a clock reset or back-dated messages" in stats["time_source"][STATE]
    assert stats["time_source"][CAM] == "header.stamp"


def test_a_stream_stored_out_of_time_order_is_only_sorted(tmp_path):
    spec = Spec(cams=[Cam(CAM)], duration=1.0, shuffle=True)
    ingest([write_recording(tmp_path / "messy.mcap", spec)], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert ds.num_frames == 6 and ds.episodes[0].stats["dropped_messages"] == {}
    assert_paired(ds)


# -- 4. camera stamps ahead of the state ----------------------------------------------------------
@pytest.mark.parametrize("ahead, said", [(S // 2, "header.stamp is 0.5 s ahead of log_time (median): "
                                                  "stamped later than received"),
                                         (30 * S, "header.stamp is 30 s ahead of log_time (median)")])
def test_camera_stamps_ahead_of_their_log_time_fall_back(tmp_path, clean, caplog, ahead, said):
    bad = rewrite(clean, tmp_path / "ahead.mcap",
                  lambda topic, i, stamp, log_time: [(stamp + (ahead if topic == CAM else 0), log_time)])
    ds, _, stats, log = _ingest(bad, tmp_path / "ds", caplog)
    assert_paired(ds)
    assert ds.num_frames == 16 and stats["time_source"][STATE] == "header.stamp"
    assert stats["time_source"][CAM].startswith(f"log_time (header.stamp implausible: {said}")
    assert f"{bad}: {CAM}: {said}" in log


def test_camera_frames_after_the_last_state_are_reported(tmp_path, clean, caplog):
    # the camera's stamps and log times both run 0.5 s ahead: 5 frames come after the last state
    bad = rewrite(clean, tmp_path / "ahead.mcap", lambda topic, i, stamp, log_time:
                  [(stamp + S // 2, log_time + S // 2)] if topic == CAM else [(stamp, log_time)])
    _, _, stats, log = _ingest(bad, tmp_path / "ds", caplog)
    said = ("5 frame(s) of camera cam_1 are stamped after the last joint state, the last 0.5 s after "
            "it, and its first frame as far after the first state: its clock may run 0.5 s ahead of "
            "the state's")
    assert f"{bad}: {said}" in log and "(`time_source`)" in log
    assert stats["clock"][CAM].startswith(said)


def test_a_camera_that_merely_starts_late_is_not_reported(tmp_path, caplog):
    path = write_recording(tmp_path / "late.mcap", Spec(cams=[Cam(CAM, phase=1.0)], duration=3.0))
    _, _, stats, log = _ingest(path, tmp_path / "ds", caplog)
    assert stats["clock"] == {} and "after the last joint state" not in log


# -- 5. frames of another size in one camera --------------------------------------------------------
def test_odd_sized_frames_are_dropped_and_reported(tmp_path, caplog):
    path = write_recording(tmp_path / "odd.mcap", Spec(cams=[Cam(CAM, odd_size=(4, 6))], duration=1.0))
    ds, summary, stats, log = _ingest(path, tmp_path / "ds", caplog)
    assert [frame_number(im) for im in ds.images("cam_1")] == [0, 2, 8, 10]  # the ticks of 4 and 6 go
    assert stats["dropped"] == {"odd-sized image:cam_1": 2} and summary["dropped_ticks"] == stats["dropped"]
    assert (f"{path}: {CAM}: a frame of 64x48 where the camera's are 32x24 (`size` S stores every "
            f"frame at S x S); the ticks using such frames are dropped") in log
    assert_paired(ds)


@pytest.mark.parametrize("w, h, size", [(32, 24, 16), (24, 24, 24)])  # (24: the camera's own size)
def test_odd_sized_frames_are_resized_with_size(tmp_path, caplog, w, h, size):
    spec = Spec(cams=[Cam(CAM, width=w, height=h, odd_size=(4, 6))], duration=1.0)
    ds, _, stats, log = _ingest(write_recording(tmp_path / "odd.mcap", spec), tmp_path / "ds", caplog,
                                size=size)
    assert [frame_number(im) for im in ds.images("cam_1")] == [0, 2, 4, 6, 8, 10]
    assert ds.images("cam_1").shape[1:] == (size, size, 3) and stats["dropped"] == {}
    assert "odd-sized" not in log


# -- 6. a log time of 1970 with sane header stamps ----------------------------------------------------
def test_a_log_time_stuck_in_1970_points_at_time_source_header(tmp_path, clean, caplog, capsys):
    bad = rewrite(clean, tmp_path / "epoch.mcap", lambda topic, i, stamp, log_time: [(stamp, 0)])
    with pytest.raises(InputError) as e:
        ingest([bad], tmp_path / "ds", IngestConfig())
    text = str(e.value)
    assert str(bad) in text and "cannot be aligned on their log times" in text
    assert "holds one value for every message (an unset recorder clock?) where its header.stamp looks " \
           "sane: `time_source` header uses the stamps" in text
    code, _, err = run_cli(["-q", "ingest", str(bad), "--out", str(tmp_path / "cli")], capsys)
    assert code == EXIT_INPUT and "--time-source header uses the stamps" in err
    ds, _, stats, _ = _ingest(bad, tmp_path / "fixed", caplog, time_source="header")
    assert ds.num_frames == 16 and stats["time_source"][CAM].startswith("header.stamp (implausible, kept")
    assert_paired(ds)


# -- 7. a camera with one message ---------------------------------------------------------------------
def test_a_camera_with_one_message_is_named_with_how_to_leave_it_out(tmp_path, capsys):
    two = write_recording(tmp_path / "two.mcap", Spec(cams=[Cam(CAM), Cam(CAM2)], duration=1.0))
    bad = rewrite(two, tmp_path / "one.mcap",
                  lambda topic, i, stamp, log_time: [] if topic == CAM and i else [(stamp, log_time)])
    with pytest.raises(InputError) as e:
        ingest([bad], tmp_path / "ds", IngestConfig())
    assert (f"{bad}: camera cam_1 ({CAM}) has 1 message(s): a single frame spans no time, so no tick "
            f"can use it; leave it out with `camera_topic` naming the cameras to keep ({CAM2})") in str(e.value)
    code, _, err = run_cli(["-q", "ingest", str(bad), "--out", str(tmp_path / "cli")], capsys)
    assert code == EXIT_INPUT and f"leave it out with --camera-topic naming the cameras to keep ({CAM2})" in err
    ingest([bad], tmp_path / "ds", IngestConfig(cameras={CAM2: None}))  # as suggested
    assert Dataset.open(tmp_path / "ds").num_frames == 6


# -- 8. a file of garbage bytes -------------------------------------------------------------------------
@pytest.mark.parametrize("name, head", [("magic.mcap", b"\x89MCAP0\r\n"), ("random.mcap", b""),
                                        ("random.bag", b""), ("magic.bag", b"#ROSBAG V2.0\n"),
                                        ("random.db3", b"")])
def test_garbage_is_not_a_readable_recording(tmp_path, capsys, name, head):
    if name.endswith((".bag", ".db3")):
        pytest.importorskip("rosbags")
    path = tmp_path / name
    path.write_bytes(head + np.random.default_rng(0).bytes(4096))
    for salvage in (False, True):
        with pytest.raises(InputError, match=f"{name}: .*not a readable recording"):
            ingest([path], tmp_path / "ds", IngestConfig(salvage=salvage))
    code, out, err = run_cli(["inspect", str(path)], capsys)
    assert code == EXIT_INPUT and "not a readable recording" in err and "camera" not in err
    code, out, err = run_cli(["-q", "ingest", str(path), "--out", str(tmp_path / "ds"), "--salvage"], capsys)
    assert code == EXIT_INPUT and "not a readable recording" in err and "camera" not in err
    assert not (tmp_path / "ds").exists()


# -- 9. a bundle whose .npy holds objects ---------------------------------------------------------------
MARKER: dict = {}


def _plant(path: str) -> dict:
    Path(path).write_text("code from the file ran")
    return {}


class _Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (_plant, (self.marker,))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from tests.knn.helpers import make_bundle
    from tests.synthetic import make_dataset

    root = tmp_path_factory.mktemp("bundle")
    ds = make_dataset(root / "ds", episodes=2, frames=8)
    return ds, make_bundle(root, ds, options={"k": 3})


def _replace_table(path: Path, rel: str, array: np.ndarray) -> None:
    np.save(path / rel, array, allow_pickle=True)
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["files"][rel] = sha256_file(path / rel)  # re-hashed: it passes the integrity check
    (path / "manifest.json").write_text(json.dumps(manifest))
    seal_manifest(path)


@pytest.mark.parametrize("kind", ["objects", "text"])
def test_a_bundle_table_of_objects_is_a_damaged_input(built, tmp_path, capsys, kind):
    from holodex_cli.bundle.format import BundleError
    from holodex_cli.runtime import Policy

    ds, original = built
    path = tmp_path / "policy"
    shutil.copytree(original, path)
    n = len(np.load(path / "tables" / "state.npy"))
    marker = tmp_path / "marker"
    if kind == "objects":
        table = np.array([_Payload(marker)] * n, dtype=object)
        assert pickle.loads(pickle.dumps(table[0])) == {} and marker.exists()  # the payload is real
        marker.unlink()
        said = "tables/state.npy holds Python objects, which are never unpickled; re-export"
    else:
        table, said = np.array(["abc"] * n), "tables/state.npy holds <U3 values, not numbers; re-export"
    _replace_table(path, "tables/state.npy", table)
    with pytest.raises(BundleError, match=f"{path}: {said}") as e:
        Policy.load(path)
    assert e.value.exit_code == EXIT_INPUT
    code, _, err = run_cli(["-q", "act", str(path), str(ds.path)], capsys)
    assert code == EXIT_INPUT and said in err and "Traceback" not in err
    assert not marker.exists()
