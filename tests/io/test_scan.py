"""The timing pass (``holodex_cli.io.scan``): runs of alike JointState messages decoded together
give what decoding each one does (``_JointRun`` against the per-message path)."""

import numpy as np
import pytest

from holodex_cli.errors import InputError
from holodex_cli.io import scan as scan_module
from holodex_cli.io.mcap_source import McapRecording
from holodex_cli.io.scan import scan
from tests.io.recordings import Cam, Spec, cdr_encode, write_recording


def _per_message(monkeypatch):
    """Switch runs off: every JointState message goes through the per-message decoder."""
    monkeypatch.setattr(scan_module._JointRun, "take", lambda self, data, ordinal, log_time: False)


def _streams(path, **kw):
    with McapRecording(path) as rec:
        return scan(rec, ["/joint_states", "/cam_1/color/image_raw/compressed"], **kw)


def _same(a, b):
    assert a.keys() == b.keys()
    for t in a:
        x, y = a[t], b[t]
        np.testing.assert_array_equal(x.times, y.times)
        np.testing.assert_array_equal(x.ordinals, y.ordinals)
        assert (x.count, x.nonfinite, x.malformed, x.names, x.time_source) == \
            (y.count, y.nonfinite, y.malformed, y.names, y.time_source)
        if x.values is None:
            assert y.values is None
        else:
            np.testing.assert_array_equal(x.values, y.values)


@pytest.mark.parametrize("spec", [
    Spec(cams=[Cam()], duration=2.0),
    Spec(cams=[Cam()], duration=2.0, nan_at=(3, 50, 51, 120)),  # dropped inside runs
    Spec(cams=[Cam()], duration=2.0, shuffled_names=True),  # the layout changes every message
    Spec(cams=[Cam()], duration=2.0, duplicate_states=5, latency_ns=3_000_000),
], ids=["plain", "nan", "names-alternate", "duplicates"])
@pytest.mark.parametrize("flush", [8192, 7])  # one run, or flushed every 7 messages
def test_runs_give_the_per_message_result(tmp_path, monkeypatch, spec, flush):
    path = write_recording(tmp_path / "r.mcap", spec)
    monkeypatch.setattr(scan_module._JointRun, "FLUSH", flush)
    fast = _streams(path)
    with monkeypatch.context() as m:
        _per_message(m)
        slow = _streams(path)
    _same(fast, slow)
    assert fast["/joint_states"].nonfinite == len(spec.nan_at)
    assert len(fast["/joint_states"].times) > 150


def _joint_recording(path, blocks):
    """An MCAP of JointState messages only: ``blocks`` of (count, names, frame_id, positions
    listed), a joint's value ``10 * joint number + message number / 1000``."""
    from mcap.writer import Writer

    from holodex_cli.io.ros2_schemas import SCHEMAS, header

    msgs, k = [], 0
    for count, names, frame_id, listed in blocks:
        for _ in range(count):
            ns = 1_700_000_000 * 10**9 + k * 10_000_000
            pos = [10.0 * int(n[1:]) + k / 1000 for n in names][:listed]
            msgs.append((ns, {"header": header(ns, frame_id), "name": names, "position": pos,
                              "velocity": [], "effort": []}))
            k += 1
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096)
        w.start(profile="ros2")
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg",
                                SCHEMAS["sensor_msgs/msg/JointState"].encode())
        cid = w.register_channel("/joint_states", "cdr", sid)
        for (ns, _), data in zip(msgs, cdr_encode("sensor_msgs/msg/JointState", [m for _, m in msgs])):
            w.add_message(cid, log_time=ns, data=data, publish_time=ns)
        w.finish()
    return path, k


def test_runs_end_where_the_layout_changes(tmp_path, monkeypatch):
    """Runs of each layout (joint order, frame_id, a malformed position count), reordered into the
    first message's joint order, as the per-message path does."""
    fwd = [f"j{i}" for i in range(4)]
    path, n = _joint_recording(tmp_path / "j.mcap", [
        (30, fwd, "hand", 4), (25, fwd[::-1], "hand", 4), (10, fwd, "base_link", 4),
        (5, fwd, "hand", 3), (20, fwd, "hand", 4)])
    layouts = []
    original = scan_module._JointRun.__init__

    def record(self, layout):
        layouts.append((layout.names, layout.prefix))
        original(self, layout)

    monkeypatch.setattr(scan_module._JointRun, "__init__", record)
    with McapRecording(path) as rec:
        fast = scan(rec, ["/joint_states"])
    s = fast["/joint_states"]
    assert len(layouts) == 4  # the malformed block starts no run
    assert s.names == fwd and s.malformed == 5 and len(s.times) == n - 5
    message = np.delete(np.arange(n), np.arange(65, 70))
    np.testing.assert_allclose(s.values, 10.0 * np.arange(4)[None, :] + message[:, None] / 1000)
    np.testing.assert_array_equal(s.ordinals, message)
    monkeypatch.setattr(scan_module._JointRun, "__init__", original)
    _per_message(monkeypatch)
    with McapRecording(path) as rec:
        _same(fast, scan(rec, ["/joint_states"]))


def test_non_finite_positions_in_a_run_fail_with_the_message_named(tmp_path, monkeypatch):
    path = write_recording(tmp_path / "r.mcap", Spec(cams=[Cam()], duration=2.0, nan_at=(60,)))
    with pytest.raises(InputError) as fast:
        _streams(path, fail_on_nan=True)
    _per_message(monkeypatch)
    with pytest.raises(InputError) as slow:
        _streams(path, fail_on_nan=True)
    assert str(fast.value) == str(slow.value)
    assert "message 60 has non-finite joint positions" in str(fast.value)
