"""Fast paths for the two hot ROS 2 CDR layouts ingest reads in bulk.

A recording holds ~300 JointState and ~100 image messages per second; decoding each with the
generic (pure Python) ROS 2 decoder costs tens of microseconds. These readers take only what
ingest needs straight from the bytes: the header stamp of an image, the stamp, names and
positions of a JointState. They return None on anything unexpected, and the caller falls back
to the generic decoder; tests check them against mcap_ros2's decoder.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from holodex_cli.io.messages import JointMessage

_NAMES_CACHE: dict[bytes, list[str]] = {}
_LAST_NAMES: tuple[bytes, list[str]] = (b"", [])


def _plain_cdr(data: bytes | memoryview) -> str | None:
    """Byte order of a plain CDR payload ("<" / ">"), None for anything else (XCDR2, PL_CDR...)."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    return "<" if data[1] == 1 else ">"


def header_stamp(data: bytes | memoryview) -> int | None:
    """``header.stamp`` (ns) of a message whose first field is a std_msgs/Header."""
    order = _plain_cdr(data)
    if order is None:
        return None
    sec, nsec = struct.unpack_from(order + "iI", data, 4)
    return sec * 1_000_000_000 + nsec


@dataclass(frozen=True)
class JointLayout:
    """Where the stamp and positions lie in every JointState payload that shares one frame_id,
    one name list and one position count with the message it was read from: a run of such
    messages (a joint-state topic, 300 a second) decodes with a few numpy calls."""

    order: str  # "<" or ">"
    head: bytes  # payload bytes 0-1 (the encapsulation kind)
    prefix: bytes  # payload bytes from 12 (after the stamp) up to the first position
    offset: int  # of the first position (= 12 + len(prefix))
    count: int  # positions
    names: tuple[str, ...]

    def matches(self, data: bytes | memoryview) -> bool:
        end = self.offset
        return (len(data) >= end + 8 * self.count and data[12:end] == self.prefix
                and data[:2] == self.head)


def joint_state_and_layout(data: bytes | memoryview) -> tuple[JointMessage, JointLayout] | None:
    """``joint_state`` and the payload's layout from one parse (None where ``joint_state``
    would return None)."""
    parsed = _joint_fields(data)
    if parsed is None:
        return None
    order, stamp, names, offset, count = parsed
    msg = _joint_message(data, order, stamp, names, offset, count)
    if msg is None:
        return None
    return msg, JointLayout(order, bytes(data[:2]), bytes(data[12:offset]), offset, count, tuple(names))


def joint_rows(layout: JointLayout, stamps: bytes | bytearray, positions: bytes | bytearray
               ) -> tuple[np.ndarray, np.ndarray]:
    """(n,) stamps (ns) and (n, count) float64 positions from the concatenated stamp bytes
    (payload bytes 4-11 of each message) and position bytes of ``layout``'s messages."""
    st = np.frombuffer(stamps, dtype=[("sec", layout.order + "i4"), ("nsec", layout.order + "u4")])
    ns = st["sec"].astype(np.int64) * 1_000_000_000 + st["nsec"].astype(np.int64)
    pos = np.frombuffer(positions, dtype=layout.order + "f8").astype(np.float64)
    return ns, pos.reshape(len(ns), layout.count)


def joint_state(data: bytes | memoryview) -> JointMessage | None:
    """stamp, names and positions of a sensor_msgs/msg/JointState (velocity/effort ignored)."""
    parsed = _joint_fields(data)
    return None if parsed is None else _joint_message(data, *parsed)


def _joint_message(data: bytes | memoryview, order: str, stamp: int, names: list[str], offset: int,
                   count: int) -> JointMessage | None:
    try:
        position = np.frombuffer(data, dtype=order + "f8", count=count, offset=offset).astype(np.float64)
    except ValueError:
        return None
    return JointMessage(stamp_ns=stamp, names=list(names), position=position)


def _joint_fields(data: bytes | memoryview) -> tuple[str, int, list[str], int, int] | None:
    """(byte order, stamp ns, names, offset of the first position, position count)."""
    order = _plain_cdr(data)
    if order is None:
        return None
    try:
        u32 = struct.Struct(order + "I")
        sec, nsec = struct.unpack_from(order + "iI", data, 4)
        # offsets are aligned relative to the payload after the 4-byte encapsulation header
        pos = 12
        (n,) = u32.unpack_from(data, pos)  # frame_id length (with its NUL)
        pos += 4 + n
        pos += (-(pos - 4)) % 4
        (count,) = u32.unpack_from(data, pos)
        pos += 4
        names_start = pos
        global _LAST_NAMES
        last_key, last_names = _LAST_NAMES
        if last_key and count == len(last_names) and data[names_start:names_start + len(last_key)] == last_key:
            pos, names, key = names_start + len(last_key), last_names, last_key  # same as last time
        else:
            for _ in range(count):
                pos += (-(pos - 4)) % 4
                (n,) = u32.unpack_from(data, pos)
                pos += 4 + n
            key = bytes(data[names_start:pos])
            names = _NAMES_CACHE.get(key)
        if names is None:
            names, p = [], names_start
            for _ in range(count):
                p += (-(p - 4)) % 4
                (n,) = u32.unpack_from(data, p)
                names.append(bytes(data[p + 4:p + 3 + n]).decode())
                p += 4 + n
            if len(_NAMES_CACHE) < 1024:
                _NAMES_CACHE[key] = names
        _LAST_NAMES = (key, names)
        pos += (-(pos - 4)) % 4
        (npos,) = u32.unpack_from(data, pos)
        pos += 4
        if npos:
            pos += (-(pos - 4)) % 8
        if pos + 8 * npos > len(data):
            return None
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return order, sec * 1_000_000_000 + nsec, names, pos, npos
