"""Implausible header stamps are detected per stream, warned about, replaced by log time and
recorded in the dataset's time_source (issue 11: silently wrong data)."""

from __future__ import annotations

import json
import logging
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from holodex_cli.io.align import choose_time_source, stamp_problem
from holodex_cli.io.dataset import Dataset
from holodex_cli.io.ingest import IngestConfig, ingest
from tests.io.recordings import JOINTS, T0, Cam, Spec, frame_number, frame_times, joint_value, write_recording

S = 1_000_000_000
MS = 1_000_000
CAM = "/cam_1/color/image_raw/compressed"
STATE = "/joint_states"


def restamp(src: Path, out: Path, topic: str, change) -> Path:
    """Copy an MCAP, rewriting ``topic``'s CDR header.stamp as ``change(stamp_ns, log_time_ns)``."""
    with open(src, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start(profile="ros2", library="holodex-tests")
        schemas, channels = {}, {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas[schema.id], channel.metadata)
            data = bytearray(msg.data)
            if channel.topic == topic:
                sec, nsec = struct.unpack_from("<iI", data, 4)
                new = change(sec * S + nsec, msg.log_time)
                struct.pack_into("<iI", data, 4, new // S, new % S)
            w.add_message(channels[channel.id], log_time=msg.log_time, data=bytes(data),
                          publish_time=msg.publish_time, sequence=msg.sequence)
        w.finish()
    return out


def expected_frames(spec, cam, ticks):
    ft = frame_times(spec, cam)
    times = np.array([t for _, t in ft])
    return [ft[i][0] for i in np.searchsorted(times, ticks, side="right") - 1]


@pytest.fixture
def clean(tmp_path):
    spec = Spec(cams=[Cam(CAM, rate=10)], duration=3.0)  # log_time = the true stamp
    return spec, write_recording(tmp_path / "clean.mcap", spec)


def _ingest(path, out, caplog, **cfg):
    with caplog.at_level(logging.WARNING):
        ingest([path], out, IngestConfig(**cfg))
    ds = Dataset.open(out)
    return ds, ds.episodes[0].stats["time_source"], caplog.text


def _frames_ok(ds, spec):
    return [frame_number(im) for im in ds.images("cam_1")] == expected_frames(spec, spec.cams[0], ds.timestamps)


# -- the checks themselves ------------------------------------------------------------------
def test_plausible_stamps_pass():
    rng = np.random.default_rng(0)
    stamps = T0 + np.arange(100) * 100 * MS
    log = stamps + rng.integers(2 * MS, 40 * MS, 100)  # received a little after acquisition
    assert stamp_problem(stamps, log) is None
    swapped = stamps.copy()
    swapped[[10, 11]] = swapped[[11, 10]]  # out of order by 100 ms: sorted later, not a reset
    assert stamp_problem(swapped, log) is None
    c = choose_time_source(stamps, log)
    assert c.source == "header.stamp" and c.problem is None and (c.times == stamps).all()


def test_stamps_ahead_of_log_time_are_implausible():
    log = T0 + np.arange(100) * 100 * MS
    ahead = log + 3 * S
    assert "3 s ahead of log_time (median): another clock" in stamp_problem(ahead, log)
    drifting = log + np.where(np.arange(100) >= 70, 2 * S, 5 * MS)  # the last 30% run ahead
    problem = stamp_problem(drifting, log)
    assert "runs up to 2 s ahead of log_time (30 of 100 messages, the first at log time +7 s)" in problem
    c = choose_time_source(drifting, log)
    assert c.source == "log_time" and c.problem == problem and (c.times == log).all()
    forced = choose_time_source(drifting, log, "header")
    assert forced.source == "header.stamp" and forced.problem == problem
    assert choose_time_source(drifting, log, "log").problem is None  # not even looked at


def test_a_clock_reset_is_implausible():
    log = T0 + np.arange(100) * 100 * MS
    reset = log - np.where(np.arange(100) >= 60, 30 * S, 0)  # back 30 s at message 60
    problem = stamp_problem(reset, log)
    assert problem == "header.stamp jumps back 30 s at log time +6 s (1 such jump(s)): a clock reset"
    assert choose_time_source(reset, log).source == "log_time"


def test_unstamped_messages_are_not_a_problem():
    log = T0 + np.arange(10) * 100 * MS
    assert stamp_problem(np.zeros(10, np.int64), log) is None
    c = choose_time_source(np.zeros(10, np.int64), log)
    assert (c.source, c.problem) == ("log_time", None)


# -- end to end -------------------------------------------------------------------------------
def test_a_camera_stamped_seconds_ahead_falls_back_to_log_time(tmp_path, clean, caplog):
    spec, path = clean
    bad = restamp(path, tmp_path / "ahead.mcap", CAM, lambda st, lg: st + 4 * S)
    ds, source, log = _ingest(bad, tmp_path / "ds", caplog)
    assert source[STATE] == "header.stamp"
    assert source[CAM].startswith("log_time (header.stamp implausible: header.stamp is 4 s ahead of log_time")
    assert f"{bad}: {CAM}: header.stamp is 4 s ahead of log_time" in log and "using log_time" in log
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert manifest["episodes"][0]["stats"]["time_source"][CAM] == source[CAM]  # said in the manifest
    assert _frames_ok(ds, spec) and ds.num_frames == 16  # the right frames, the whole span
    np.testing.assert_allclose(ds.states[:, 1], joint_value(1, (ds.timestamps - T0) / S), atol=1e-6)


def test_a_camera_drifting_ahead_late_in_the_recording_falls_back(tmp_path, clean, caplog):
    spec, path = clean
    bad = restamp(path, tmp_path / "drift.mcap", CAM,
                  lambda st, lg: st + (3 * S if st - T0 >= 2 * S else 0))
    ds, source, log = _ingest(bad, tmp_path / "ds", caplog)
    assert "runs up to 3 s ahead of log_time" in source[CAM] and source[STATE] == "header.stamp"
    assert _frames_ok(ds, spec) and ds.num_frames == 16
    # what the stamps would have given: wrong frames after 2 s (the user asked for them, warned)
    forced, source, log = _ingest(bad, tmp_path / "forced", caplog, time_source="header")
    assert source[CAM].startswith("header.stamp (implausible, kept by `time_source` header")
    assert "kept header.stamp as `time_source` header asks" in log and not _frames_ok(forced, spec)


def test_a_clock_reset_mid_recording_falls_back_per_stream(tmp_path, clean, caplog):
    spec, path = clean
    bad = restamp(path, tmp_path / "reset.mcap", STATE,
                  lambda st, lg: st - (100 * S if st - T0 >= 1.8 * S else 0))
    ds, source, log = _ingest(bad, tmp_path / "ds", caplog)
    assert source[CAM] == "header.stamp"
    assert "jumps back 100 s at log time +1.8 s" in source[STATE] and "a clock reset" in log
    assert ds.num_frames == 16 and _frames_ok(ds, spec)
    t = (ds.timestamps - T0) / S
    np.testing.assert_allclose(ds.states, np.stack([joint_value(j, t) for j in range(len(JOINTS))], 1),
                               atol=1e-6)


def test_clean_recording_warns_nothing(tmp_path, clean, caplog):
    spec, path = clean
    ds, source, log = _ingest(path, tmp_path / "ds", caplog)
    assert set(source.values()) == {"header.stamp"} and "implausible" not in log and _frames_ok(ds, spec)
