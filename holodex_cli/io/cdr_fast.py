"""Fast paths for the two hot ROS 2 CDR layouts ingest reads in bulk.

A recording holds ~300 JointState and ~100 image messages per second; decoding each with the
generic (pure Python) ROS 2 decoder costs tens of microseconds. These readers take only what
ingest needs straight from the bytes: the header stamp of an image, the stamp, names and
positions of a JointState. They return None on anything unexpected, and the caller falls back
to the generic decoder; tests check them against mcap_ros2's decoder.
"""

from __future__ import annotations

import struct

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


def joint_state(data: bytes | memoryview) -> JointMessage | None:
    """stamp, names and positions of a sensor_msgs/msg/JointState (velocity/effort ignored)."""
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
        position = np.frombuffer(data, dtype=order + "f8", count=npos, offset=pos).astype(np.float64)
    except (struct.error, UnicodeDecodeError, ValueError):
        return None
    return JointMessage(stamp_ns=sec * 1_000_000_000 + nsec, names=list(names), position=position)
