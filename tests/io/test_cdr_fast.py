import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from holodex_cli.io import cdr_fast
from holodex_cli.io.ros2_schemas import header
from tests.io.recordings import cdr_encode


def _generic(schema: str, data: bytes):
    """The reference: mcap_ros2's generic decoder on the same bytes."""
    from mcap.writer import Writer

    from holodex_cli.io.ros2_schemas import SCHEMAS

    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    sid = w.register_schema(schema, "ros2msg", SCHEMAS[schema].encode())
    w.add_message(w.register_channel("/x", "cdr", sid), log_time=0, data=data, publish_time=0)
    w.finish()
    buf.seek(0)
    return next(make_reader(buf, decoder_factories=[DecoderFactory()]).iter_decoded_messages()).decoded_message


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "base_link_x"])
@pytest.mark.parametrize("names", [[], ["j"], ["joint_0", "j1", "long_joint_name_2"]])
def test_joint_state_matches_generic_decoder(frame_id, names):
    pos = [float(i) * 0.25 - 1.0 for i in range(len(names))]
    msg = {"header": header(1_234_567_890_123, frame_id), "name": names, "position": pos,
           "velocity": [1.0] * len(names), "effort": []}
    data = cdr_encode("sensor_msgs/msg/JointState", [msg])[0]
    fast = cdr_fast.joint_state(data)
    ref = _generic("sensor_msgs/msg/JointState", data)
    assert fast is not None
    assert fast.names == list(ref.name) == names
    np.testing.assert_array_equal(fast.position, np.asarray(ref.position, np.float64))
    assert fast.stamp_ns == ref.header.stamp.sec * 10**9 + ref.header.stamp.nanosec == 1_234_567_890_123


def test_joint_state_names_cache_does_not_leak_between_layouts():
    a = cdr_encode("sensor_msgs/msg/JointState", [
        {"header": header(1), "name": ["a", "b"], "position": [1.0, 2.0], "velocity": [], "effort": []},
        {"header": header(2), "name": ["a", "b", "c"], "position": [1.0, 2.0, 3.0], "velocity": [], "effort": []},
        {"header": header(3), "name": ["b", "a"], "position": [5.0, 6.0], "velocity": [], "effort": []},
    ])
    got = [cdr_fast.joint_state(d) for d in a]
    assert [g.names for g in got] == [["a", "b"], ["a", "b", "c"], ["b", "a"]]
    assert got[2].position.tolist() == [5.0, 6.0]


def test_header_stamp_and_non_cdr_bytes():
    data = cdr_encode("sensor_msgs/msg/CompressedImage",
                      [{"header": header(42_000_000_007, "cam"), "format": "jpeg", "data": b"\xff\xd8\xff"}])[0]
    assert cdr_fast.header_stamp(data) == 42_000_000_007
    assert cdr_fast.header_stamp(b"\x00\x07" + data[2:]) is None  # not plain CDR
    assert cdr_fast.joint_state(b"\x01\x00" + b"\0" * 30) is None
    assert cdr_fast.joint_state(data[:14]) is None  # truncated


def test_joint_layout_matches_its_kind_only():
    a, b, c = cdr_encode("sensor_msgs/msg/JointState", [
        {"header": header(1, "hand"), "name": ["a", "b"], "position": [1.0, 2.0], "velocity": [], "effort": []},
        {"header": header(2, "hand"), "name": ["a", "b"], "position": [3.0, 4.0], "velocity": [0.0], "effort": []},
        {"header": header(3, "hand"), "name": ["b", "a"], "position": [5.0, 6.0], "velocity": [], "effort": []},
    ])
    msg, layout = cdr_fast.joint_state_and_layout(a)
    ref = cdr_fast.joint_state(a)
    assert (msg.stamp_ns, msg.names, msg.position.tolist()) == (ref.stamp_ns, ref.names, ref.position.tolist())
    assert layout.names == ("a", "b") and layout.count == 2
    assert layout.matches(a) and layout.matches(b)  # other stamp, positions and velocity: same layout
    assert not layout.matches(c) and not layout.matches(a[:layout.offset + 8])  # other names; cut short
    ns, pos = cdr_fast.joint_rows(layout, a[4:12] + b[4:12],
                                  a[layout.offset:layout.offset + 16] + b[layout.offset:layout.offset + 16])
    assert ns.tolist() == [1, 2] and pos.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert cdr_fast.joint_state_and_layout(b"\x01\x00" + b"\0" * 30) is None
