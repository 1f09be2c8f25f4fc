"""An MCAP file written the way ``ros2 bag record`` writes a real rig's topics.

ROS 2 CDR messages with ``ros2msg`` schemas (profile ``ros2``), one channel per topic, messages
in receive (``log_time``) order, header stamps carrying acquisition time. Messages are queued
and written once no earlier one can still arrive, because a camera frame is received later
than a joint state acquired after it. The file appears only when complete (temp + rename).
"""

from __future__ import annotations

import contextlib
import heapq
import os
import struct
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np
from mcap_ros2.writer import Writer

from holodex_cli.io.ros2_schemas import SCHEMAS, header

JOINT_STATES = "/allegro_hand/joint_states"
COMMANDED = "/allegro_hand/commanded_joint_states"


def color_topic(camera: str) -> str:
    return f"/{camera}/color/image_raw/compressed"


def depth_topic(camera: str) -> str:
    return f"/{camera}/aligned_depth_to_color/image_raw"


class _Cdr:
    """Little-endian CDR with the alignment rules of mcap_ros2 (offsets after the 4-byte header)."""

    __slots__ = ("buf",)

    def __init__(self, prefix: bytes = b""):
        self.buf = bytearray(prefix)

    def align(self, n: int) -> None:
        self.buf.extend(b"\0" * ((-len(self.buf)) % n))

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf.extend(struct.pack("<I", value))

    def string(self, text: str) -> None:
        data = text.encode()
        self.u32(len(data) + 1)
        self.buf.extend(data)
        self.buf.append(0)

    def stamp_and_frame(self, header_msg: Mapping[str, Any]) -> None:
        stamp = header_msg["stamp"]
        self.buf.extend(struct.pack("<iI", stamp["sec"], stamp["nanosec"]))
        self.string(header_msg["frame_id"])

    def float64s(self, values: Any) -> None:
        self.u32(len(values))
        if len(values):
            self.align(8)
            self.buf.extend(np.asarray(values, dtype="<f8").tobytes())

    def octets(self, data: bytes) -> None:
        self.u32(len(data))
        self.buf.extend(data)

    def done(self) -> bytes:
        return b"\0\x01\0\0" + bytes(self.buf)


_NAME_BLOCKS: dict[tuple[str, tuple[str, ...]], bytes] = {}


def encode_joint_state(msg: Mapping[str, Any]) -> bytes:
    """CDR of a sensor_msgs/msg/JointState, byte-identical to mcap_ros2's generic encoder but
    several times faster (the frame id and joint names, the same in every message, are cached)."""
    frame, names = msg["header"]["frame_id"], tuple(msg["name"])
    block = _NAME_BLOCKS.get((frame, names))
    if block is None:
        w = _Cdr(b"\0" * 8)  # the stamp's 8 bytes keep the alignment right
        w.string(frame)
        w.u32(len(names))
        for name in names:
            w.string(name)
        block = _NAME_BLOCKS.setdefault((frame, names), bytes(w.buf[8:]))
    stamp = msg["header"]["stamp"]
    w = _Cdr(struct.pack("<iI", stamp["sec"], stamp["nanosec"]) + block)
    for key in ("position", "velocity", "effort"):
        w.float64s(msg[key])
    return w.done()


def encode_compressed_image(msg: Mapping[str, Any]) -> bytes:
    """CDR of a sensor_msgs/msg/CompressedImage (same bytes as mcap_ros2's encoder)."""
    w = _Cdr()
    w.stamp_and_frame(msg["header"])
    w.string(msg["format"])
    w.octets(msg["data"])
    return w.done()


def encode_image(msg: Mapping[str, Any]) -> bytes:
    """CDR of a sensor_msgs/msg/Image (same bytes as mcap_ros2's encoder)."""
    w = _Cdr()
    w.stamp_and_frame(msg["header"])
    w.u32(msg["height"])
    w.u32(msg["width"])
    w.string(msg["encoding"])
    w.buf.append(msg["is_bigendian"])
    w.u32(msg["step"])
    w.octets(msg["data"])
    return w.done()


FAST_ENCODERS = {"sensor_msgs/msg/JointState": encode_joint_state,
                 "sensor_msgs/msg/CompressedImage": encode_compressed_image,
                 "sensor_msgs/msg/Image": encode_image}


class RosbagMcap:
    """Queue ROS 2 messages by receive time; ``flush(until)`` writes those received before."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.name}.partial")
        self._file = open(self._tmp, "wb")
        self._writer = Writer(self._file)
        self._schemas = {name: self._writer.register_msgdef(name, text)
                         for name, text in SCHEMAS.items()}
        encoders = getattr(self._writer, "_encoders", None)  # mcap_ros2's per-schema cache
        if isinstance(encoders, dict):  # else mcap_ros2's own (slower) encoders are used
            for name, fn in FAST_ENCODERS.items():
                encoders[self._schemas[name].id] = fn
        self._queue: list[tuple[int, int, str, str, dict]] = []
        self._order = 0
        self._sequence: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._closed = False

    def add(self, topic: str, schema: str, message: dict, log_time_ns: int) -> None:
        self._order += 1
        heapq.heappush(self._queue, (int(log_time_ns), self._order, topic, schema, message))

    def flush(self, until_ns: int | None = None) -> None:
        q = self._queue
        while q and (until_ns is None or q[0][0] <= until_ns):
            log_time, _, topic, schema, message = heapq.heappop(q)
            seq = self._sequence.get(topic, 0)
            self._sequence[topic] = seq + 1
            self._writer.write_message(topic, self._schemas[schema], message, log_time=log_time,
                                       publish_time=log_time, sequence=seq)
            self.counts[topic] = self.counts.get(topic, 0) + 1

    # -- message builders ---------------------------------------------------------------
    def joint_state(self, topic: str, stamp_ns: int, log_ns: int, names: Sequence[str],
                    position: np.ndarray, velocity: np.ndarray | None = None,
                    effort: np.ndarray | None = None) -> None:
        msg = {"header": header(stamp_ns), "name": list(names),
               "position": [float(v) for v in position],
               "velocity": [] if velocity is None else [float(v) for v in velocity],
               "effort": [] if effort is None else [float(v) for v in effort]}
        self.add(topic, "sensor_msgs/msg/JointState", msg, log_ns)

    def jpeg(self, topic: str, stamp_ns: int, log_ns: int, rgb: np.ndarray, frame_id: str,
             quality: int) -> None:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),  # cv2 wants BGR
                               [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        msg = {"header": header(stamp_ns, frame_id), "format": "jpeg", "data": buf.tobytes()}
        self.add(topic, "sensor_msgs/msg/CompressedImage", msg, log_ns)

    def depth_mm(self, topic: str, stamp_ns: int, log_ns: int, metres: np.ndarray,
                 frame_id: str) -> None:
        mm = np.clip(np.rint(metres * 1000.0), 0, 65535).astype("<u2")
        h, w = mm.shape
        msg = {"header": header(stamp_ns, frame_id), "height": h, "width": w,
               "encoding": "16UC1", "is_bigendian": 0, "step": 2 * w, "data": mm.tobytes()}
        self.add(topic, "sensor_msgs/msg/Image", msg, log_ns)

    # -- finishing ------------------------------------------------------------------------
    def close(self, metadata: Mapping[str, Mapping[str, str]] | None = None) -> Path:
        """Write what is queued and the metadata, finish the file, move it into place."""
        self.flush()
        for name, values in (metadata or {}).items():
            self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})
        self._writer.finish()
        self._file.close()
        os.replace(self._tmp, self.path)
        self._closed = True
        return self.path

    def abort(self) -> None:
        if not self._closed:
            self._file.close()
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._tmp)
            self._closed = True

    def __enter__(self) -> "RosbagMcap":
        return self

    def __exit__(self, exc_type: Any, *rest: Any) -> None:
        if exc_type is not None:
            self.abort()
