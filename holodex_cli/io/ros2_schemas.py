"""ROS 2 message definitions (``ros2msg`` schema text) for the messages holodex writes.

The text is the concatenated form ``ros2 bag record`` stores in MCAP schemas: the message's own
fields, then each dependency after a ``=====`` line and ``MSG: pkg/Type``. Used by the sim
recorder and by code-built test recordings.
"""

from __future__ import annotations

_SEP = "=" * 80

_TIME = "int32 sec\nuint32 nanosec"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id"


def _with_deps(body: str, *deps: tuple[str, str]) -> str:
    parts = [body]
    for name, text in deps:
        parts.append(f"{_SEP}\nMSG: {name}\n{text}")
    return "\n".join(parts)


_HEADER_DEPS = (("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME))

SCHEMAS: dict[str, str] = {
    "sensor_msgs/msg/JointState": _with_deps(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort",
        *_HEADER_DEPS),
    "sensor_msgs/msg/Image": _with_deps(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
        "uint32 step\nuint8[] data",
        *_HEADER_DEPS),
    "sensor_msgs/msg/CompressedImage": _with_deps(
        "std_msgs/Header header\nstring format\nuint8[] data",
        *_HEADER_DEPS),
}


def header(stamp_ns: int, frame_id: str = "") -> dict:
    """A std_msgs/Header dict for mcap_ros2's writer."""
    return {"stamp": {"sec": int(stamp_ns // 1_000_000_000), "nanosec": int(stamp_ns % 1_000_000_000)},
            "frame_id": frame_id}
