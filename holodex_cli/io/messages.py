"""Message kinds holodex reads, normalised across ROS 1, ROS 2 CDR, Foxglove protobuf and JSON.

Decoders hand back very different objects (mcap_ros2 dynamic classes, rosbags dataclasses with
numpy arrays, protobuf messages, plain JSON dicts); the functions here turn any of them into
:class:`ImageMessage` / :class:`JointMessage` so that nothing downstream cares which it was.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

RAW_IMAGE = "raw_image"
COMPRESSED_IMAGE = "compressed_image"
JOINT_STATE = "joint_state"

# normalised type name (``pkg/Type`` or ``foxglove.Type``) -> kind
_KINDS = {
    "sensor_msgs/Image": RAW_IMAGE,
    "sensor_msgs/CompressedImage": COMPRESSED_IMAGE,
    "foxglove.RawImage": RAW_IMAGE,
    "foxglove.CompressedImage": COMPRESSED_IMAGE,
    "foxglove_msgs/RawImage": RAW_IMAGE,
    "foxglove_msgs/CompressedImage": COMPRESSED_IMAGE,
    "sensor_msgs/JointState": JOINT_STATE,
}
IMAGE_KINDS = (RAW_IMAGE, COMPRESSED_IMAGE)


def normalise_type(type_name: str) -> str:
    """``sensor_msgs/msg/Image`` and ``sensor_msgs/Image`` -> ``sensor_msgs/Image``."""
    return type_name.replace("/msg/", "/")


def kind_of(type_name: str | None) -> str | None:
    """The kind of message a schema name carries (RAW_IMAGE, COMPRESSED_IMAGE, JOINT_STATE) or None."""
    return _KINDS.get(normalise_type(type_name or ""))


@dataclass
class ImageMessage:
    """One image message as recorded, before pixel decoding."""

    stamp_ns: int | None
    kind: str  # RAW_IMAGE or COMPRESSED_IMAGE
    data: bytes | memoryview | np.ndarray
    width: int = 0
    height: int = 0
    encoding: str = ""  # raw: rgb8, bgr8, 16UC1, ...
    step: int = 0
    is_bigendian: bool = False
    format: str = ""  # compressed: free-form format string ("jpeg", "16UC1; compressedDepth png")


@dataclass
class JointMessage:
    stamp_ns: int | None
    names: list[str]
    position: np.ndarray  # float64 (D,)


def _get(msg: Any, name: str, default: Any = None) -> Any:
    if isinstance(msg, dict):
        return msg.get(name, default)
    return getattr(msg, name, default)


def _time_ns(t: Any) -> int | None:
    """builtin_interfaces/Time (sec, nanosec), protobuf Timestamp (seconds, nanos), JSON (sec, nsec)."""
    if t is None:
        return None
    sec = _get(t, "sec")
    if sec is None:
        sec = _get(t, "seconds")
    nsec = _get(t, "nanosec")
    if nsec is None:
        nsec = _get(t, "nsec")
    if nsec is None:
        nsec = _get(t, "nanos", 0)
    if sec is None:
        return None
    return int(sec) * 1_000_000_000 + int(nsec or 0)


def stamp_ns(msg: Any) -> int | None:
    """Acquisition time: ``header.stamp`` (ROS) or ``timestamp`` (Foxglove); None when absent."""
    header = _get(msg, "header")
    if header is not None:
        return _time_ns(_get(header, "stamp"))
    return _time_ns(_get(msg, "timestamp"))


def _bytes(data: Any) -> bytes | memoryview | np.ndarray:
    if isinstance(data, str):  # JSON carries bytes as base64
        return base64.b64decode(data)
    if isinstance(data, (list, tuple)):
        return bytes(data)
    return data if data is not None else b""


def to_image(kind: str, msg: Any) -> ImageMessage:
    if kind == RAW_IMAGE:
        return ImageMessage(stamp_ns=stamp_ns(msg), kind=kind, data=_bytes(_get(msg, "data")),
                            width=int(_get(msg, "width", 0)), height=int(_get(msg, "height", 0)),
                            encoding=str(_get(msg, "encoding", "")), step=int(_get(msg, "step", 0) or 0),
                            is_bigendian=bool(_get(msg, "is_bigendian", False)))
    return ImageMessage(stamp_ns=stamp_ns(msg), kind=kind, data=_bytes(_get(msg, "data")),
                        format=str(_get(msg, "format", "")))


def to_joints(msg: Any) -> JointMessage:
    names: Sequence[str] = _get(msg, "name", None) or []
    pos = _get(msg, "position")
    position = np.asarray(pos if pos is not None else [], dtype=np.float64).reshape(-1)
    return JointMessage(stamp_ns=stamp_ns(msg), names=[str(n) for n in names], position=position)
