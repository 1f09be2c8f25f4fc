"""Code-built recordings with KNOWN content, for the ingest/inspect tests.

- Frame ``i`` of a camera is a flat colour that encodes ``i`` (robust to JPEG): R = 8*(i % 32) + 4,
  G = 8*(i // 32) + 4, B = 200 (so a swapped channel order shows). Depth frame ``i`` is
  ``DEPTH_BASE_MM + i`` millimetres everywhere.
- Joint ``j`` at time t (seconds after T0) is ``joint_value(j, t) = 0.1 * (j + 1) * t + 0.01 * j``:
  linear, so linear interpolation reproduces it exactly.

Everything is written with a plain ``mcap.writer.Writer`` (so chunking, compression and summary
can be varied) carrying ROS 2 CDR (bytes encoded by mcap_ros2's writer), Foxglove protobuf, or
JSON channels.
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType, IndexType, Writer

from bench._fixtures import cdr_encode
from holodex_cli.io.ros2_schemas import SCHEMAS, header

T0 = 1_700_000_000 * 1_000_000_000  # ns
DEPTH_BASE_MM = 1000
JOINTS = [f"joint_{i}" for i in range(4)]
S = 1_000_000_000


def joint_value(j: int, t_s: float | np.ndarray) -> Any:
    return 0.1 * (j + 1) * t_s + 0.01 * j


def frame_rgb(i: int, h: int, w: int) -> np.ndarray:
    img = np.empty((h, w, 3), np.uint8)
    img[..., 0] = 8 * (i % 32) + 4
    img[..., 1] = 8 * (i // 32) + 4
    img[..., 2] = 200
    return img


def frame_number(img: np.ndarray) -> int:
    """Inverse of frame_rgb (reads the centre of an RGB image)."""
    h, w = img.shape[:2]
    r, g = (float(img[h // 4:3 * h // 4, w // 4:3 * w // 4, c].mean()) for c in (0, 1))
    return int(round((r - 4) / 8)) + 32 * int(round((g - 4) / 8))


def grey_frame_number(img: np.ndarray) -> int:
    """For mono cameras (grey = R channel of frame_rgb)."""
    return int(round((float(img[..., 0].mean()) - 4) / 8))


@dataclass
class Cam:
    topic: str = "/cam_1/color/image_raw/compressed"
    encoding: str = "jpeg"  # jpeg png rgb8 bgr8 rgba8 bgra8 mono8 mono16 16UC1 32FC1 cdepth16 cdepth32
    rate: float = 10.0
    width: int = 32
    height: int = 24
    pad: int = 0  # extra bytes per row (step > width * bpp)
    phase: float = 0.0  # first frame at T0 + phase seconds
    flavour: str = "ros2"  # "ros2" (CDR), "foxglove" (protobuf), "json"
    drop: tuple[int, ...] = ()  # frame numbers not written
    corrupt: tuple[int, ...] = ()  # frame numbers written as broken JPEG bytes
    odd_size: tuple[int, ...] = ()  # frame numbers written at twice the width and height


def frame_hw(i: int, cam: Cam) -> tuple[int, int]:
    """(height, width) of frame i (twice the camera's for the frames in ``odd_size``)."""
    k = 2 if i in cam.odd_size else 1
    return k * cam.height, k * cam.width


def _raw_payload(i: int, cam: Cam) -> tuple[str, int, bytes]:
    """(encoding, step, data) of frame i as a raw image."""
    (h, w), enc = frame_hw(i, cam), cam.encoding
    rgb = frame_rgb(i, h, w)
    if enc == "rgb8":
        px = rgb
    elif enc == "bgr8":
        px = rgb[..., ::-1]
    elif enc == "rgba8":
        px = np.concatenate([rgb, np.full((h, w, 1), 255, np.uint8)], axis=2)
    elif enc == "bgra8":
        px = np.concatenate([rgb[..., ::-1], np.full((h, w, 1), 255, np.uint8)], axis=2)
    elif enc == "mono8":
        px = rgb[..., 0]
    elif enc == "mono16":
        px = rgb[..., 0].astype(np.uint16) << 8
    elif enc == "16UC1":
        px = np.full((h, w), DEPTH_BASE_MM + i, np.uint16)
    elif enc == "32FC1":
        px = np.full((h, w), (DEPTH_BASE_MM + i) / 1000.0, np.float32)
    else:
        raise ValueError(enc)
    px = np.ascontiguousarray(px)
    row = px.reshape(h, -1).view(np.uint8)
    if cam.pad:
        row = np.concatenate([row, np.full((h, cam.pad), 7, np.uint8)], axis=1)
    return enc, row.shape[1], row.tobytes()


def _compressed_payload(i: int, cam: Cam) -> tuple[str, bytes]:
    h, w = frame_hw(i, cam)
    if i in cam.corrupt:
        return "jpeg", b"\xff\xd8\xff\xe0" + bytes(range(64))
    if cam.encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", frame_rgb(i, h, w)[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
        return "jpeg", buf.tobytes()
    if cam.encoding == "png":
        ok, buf = cv2.imencode(".png", frame_rgb(i, h, w)[..., ::-1])
        return "bgr8; png compressed", buf.tobytes()  # format string is free-form
    if cam.encoding == "cdepth16":
        ok, buf = cv2.imencode(".png", np.full((h, w), DEPTH_BASE_MM + i, np.uint16))
        return "16UC1; compressedDepth", struct.pack("<iff", 0, 0.0, 0.0) + buf.tobytes()
    if cam.encoding == "cdepth32":
        # inverse-depth quantisation of compressed_depth_image_transport: v = a / d + b
        a, b = 60000.0, 0.0
        d = (DEPTH_BASE_MM + i) / 1000.0
        v = np.full((h, w), a / d + b, np.float64)
        ok, buf = cv2.imencode(".png", np.rint(v).astype(np.uint16))
        return "32FC1; compressedDepth png", struct.pack("<iff", 0, a, b) + buf.tobytes()
    raise ValueError(cam.encoding)


COMPRESSED = ("jpeg", "png", "cdepth16", "cdepth32")


def _stamp(ns: int) -> dict:
    return {"sec": ns // S, "nsec": ns % S}


@dataclass
class Spec:
    cams: list[Cam] = field(default_factory=lambda: [Cam()])
    duration: float = 3.0
    state_topic: str = "/joint_states"
    state_rate: float = 100.0
    joints: list[str] = field(default_factory=lambda: list(JOINTS))
    command_topic: str | None = None
    latency_ns: int = 0  # log_time = stamp + latency
    stamps: bool = True  # False: header stamps are zero
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    nan_at: tuple[int, ...] = ()  # state message indices with NaN positions
    shuffled_names: bool = False  # every other state message lists the joints in reverse
    shuffle: bool = False  # write messages in a scrambled order
    duplicate_states: int = 0  # repeat the first N state messages (same stamp)
    state_json: bool = False  # joint states as JSON instead of CDR
    state_duration: float | None = None  # joint states stop earlier than the cameras
    state_names: bool = True  # False: JointState messages carry no joint names


def _state_messages(spec: Spec) -> list[tuple[int, dict]]:
    n = int((spec.state_duration or spec.duration) * spec.state_rate) + 1
    out = []
    for k in range(n):
        t = k / spec.state_rate
        names = list(spec.joints)
        pos = [joint_value(j, t) for j in range(len(names))]
        if k in spec.nan_at:
            pos[0] = float("nan")
        if spec.shuffled_names and k % 2:
            names, pos = names[::-1], pos[::-1]
        ns = T0 + int(round(t * S))
        names = names if spec.state_names else []
        out.append((ns, {"header": header(ns if spec.stamps else 0), "name": names, "position": pos,
                         "velocity": [], "effort": []}))
    out = out[:spec.duplicate_states] + out
    return out


def write_recording(path: str | Path, spec: Spec | None = None, *, chunked: bool = True,
                    compression: str = "zstd", summary: bool = True, chunk_size: int = 16 * 1024,
                    window: tuple[float, float] | None = None) -> Path:
    """Write ``spec`` as an MCAP file; returns the path. ``window`` (seconds after T0, [start, end))
    writes only the messages logged in it: the parts of a split bag."""
    spec = spec or Spec()
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
    kw: dict[str, Any] = {}
    if not summary:
        kw = dict(index_types=IndexType.NONE, repeat_channels=False, repeat_schemas=False,
                  use_statistics=False, use_summary_offsets=False)
    path = Path(path)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=comp, use_chunking=chunked, **kw)
        w.start(profile="ros2", library="holodex-tests")
        records: list[tuple[int, int, bytes]] = []  # (log_time, channel, data)
        _add_states(w, spec, records)
        for cam in spec.cams:
            _add_camera(w, spec, cam, records)
        if window is not None:
            lo, hi = (T0 + int(round(w * S)) for w in window)
            records = [r for r in records if lo <= r[0] < hi]
        order = sorted(range(len(records)), key=lambda k: (records[k][0], k))
        if spec.shuffle:
            rng = np.random.default_rng(0)
            order = list(rng.permutation(len(records)))
        for seq, k in enumerate(order):
            log_time, channel, data = records[k]
            w.add_message(channel, log_time=log_time, data=data, publish_time=log_time, sequence=seq)
        for name, md in spec.metadata.items():
            w.add_metadata(name, md)
        w.finish()
    return path


def _add_states(w: Writer, spec: Spec, records: list) -> None:
    msgs = _state_messages(spec)
    topics = [spec.state_topic] + ([spec.command_topic] if spec.command_topic else [])
    for topic in topics:
        offset = 0.5 if topic == spec.command_topic else 0.0  # command = state + 0.5
        ms = [(ns, {**m, "position": [p + offset for p in m["position"]]}) for ns, m in msgs]
        if spec.state_json:
            sid = w.register_schema("sensor_msgs/msg/JointState", "jsonschema", b"{}")
            cid = w.register_channel(topic, "json", sid)
            datas = [json.dumps({"header": {"stamp": {"sec": m["header"]["stamp"]["sec"],
                                                       "nanosec": m["header"]["stamp"]["nanosec"]}},
                                 "name": m["name"], "position": m["position"]}).encode() for _, m in ms]
        else:
            sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg",
                                    SCHEMAS["sensor_msgs/msg/JointState"].encode())
            cid = w.register_channel(topic, "cdr", sid)
            datas = cdr_encode("sensor_msgs/msg/JointState", [m for _, m in ms])
        for (ns, _), data in zip(ms, datas):
            records.append((ns + spec.latency_ns, cid, data))


def frame_times(spec: Spec, cam: Cam) -> list[tuple[int, int]]:
    n = int((spec.duration - cam.phase) * cam.rate) + 1
    return [(i, T0 + int(round((cam.phase + i / cam.rate) * S))) for i in range(n) if i not in cam.drop]


def _add_camera(w: Writer, spec: Spec, cam: Cam, records: list) -> None:
    frames = frame_times(spec, cam)
    compressed = cam.encoding in COMPRESSED
    if cam.flavour == "ros2":
        name = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        sid = w.register_schema(name, "ros2msg", SCHEMAS[name].encode())
        cid = w.register_channel(cam.topic, "cdr", sid)
        msgs = []
        for i, ns in frames:
            hdr = header(ns if spec.stamps else 0)
            if compressed:
                fmt, data = _compressed_payload(i, cam)
                msgs.append({"header": hdr, "format": fmt, "data": data})
            else:
                enc, step, data = _raw_payload(i, cam)
                h, w = frame_hw(i, cam)
                msgs.append({"header": hdr, "height": h, "width": w, "encoding": enc,
                             "is_bigendian": 0, "step": step, "data": data})
        datas = cdr_encode(name, msgs)
    elif cam.flavour == "foxglove":
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
        from google.protobuf.timestamp_pb2 import Timestamp
        from mcap_protobuf.schema import register_schema

        cls = CompressedImage if compressed else RawImage
        sid = register_schema(w, cls)
        cid = w.register_channel(cam.topic, "protobuf", sid)
        datas = []
        for i, ns in frames:
            ts = Timestamp(seconds=ns // S, nanos=ns % S) if spec.stamps else Timestamp()
            if compressed:
                fmt, data = _compressed_payload(i, cam)
                datas.append(CompressedImage(timestamp=ts, frame_id="cam", data=data, format=fmt).SerializeToString())
            else:
                enc, step, data = _raw_payload(i, cam)
                datas.append(RawImage(timestamp=ts, frame_id="cam", width=cam.width, height=cam.height,
                                      encoding=enc, step=step, data=data).SerializeToString())
    else:  # JSON with a jsonschema schema, bytes as base64
        name = "foxglove.CompressedImage" if compressed else "foxglove.RawImage"
        sid = w.register_schema(name, "jsonschema", json.dumps({"title": name}).encode())
        cid = w.register_channel(cam.topic, "json", sid)
        datas = []
        for i, ns in frames:
            ts = _stamp(ns) if spec.stamps else {"sec": 0, "nsec": 0}
            if compressed:
                fmt, data = _compressed_payload(i, cam)
                msg = {"timestamp": ts, "frame_id": "cam", "format": fmt, "data": base64.b64encode(data).decode()}
            else:
                enc, step, data = _raw_payload(i, cam)
                msg = {"timestamp": ts, "frame_id": "cam", "width": cam.width, "height": cam.height,
                       "encoding": enc, "step": step, "data": base64.b64encode(data).decode()}
            datas.append(json.dumps(msg).encode())
    for (_, ns), data in zip(frames, datas):
        records.append((ns + spec.latency_ns, cid, data))


def truncate(path: Path, fraction: float, out: Path | None = None) -> Path:
    """A copy of ``path`` cut to ``fraction`` of its bytes."""
    data = path.read_bytes()
    out = out or path.with_name(path.stem + "_truncated.mcap")
    out.write_bytes(data[:int(len(data) * fraction)])
    return out


def write_rosbags(path: str | Path, spec: Spec, kind: str = "ros1") -> Path:
    """``spec`` (ROS cameras: raw encodings and jpeg/png) as a ROS 1 .bag or a ROS 2 sqlite3 bag
    folder, written with the rosbags library."""
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def hdr(ns: int) -> Any:
        t = Time(sec=ns // S, nanosec=ns % S)
        return Header(seq=0, stamp=t, frame_id="f") if kind == "ros1" else Header(stamp=t, frame_id="f")

    records: list[tuple[int, str, Any, str]] = []
    for ns, m in _state_messages(spec):
        js = T["sensor_msgs/msg/JointState"](header=hdr(ns), name=m["name"], position=np.array(m["position"]),
                                             velocity=np.zeros(0), effort=np.zeros(0))
        records.append((ns + spec.latency_ns, spec.state_topic, js, "sensor_msgs/msg/JointState"))
    for cam in spec.cams:
        for i, ns in frame_times(spec, cam):
            if cam.encoding in COMPRESSED:
                fmt, data = _compressed_payload(i, cam)
                msg, mt = T["sensor_msgs/msg/CompressedImage"](header=hdr(ns), format=fmt,
                                                             data=np.frombuffer(data, np.uint8)), \
                    "sensor_msgs/msg/CompressedImage"
            else:
                enc, step, data = _raw_payload(i, cam)
                msg, mt = T["sensor_msgs/msg/Image"](header=hdr(ns), height=cam.height, width=cam.width, encoding=enc,
                                                   is_bigendian=0, step=step, data=np.frombuffer(data, np.uint8)), \
                    "sensor_msgs/msg/Image"
            records.append((ns + spec.latency_ns, cam.topic, msg, mt))
    records.sort(key=lambda r: r[0])
    if kind == "ros1":
        from rosbags.rosbag1 import Writer as Bag1Writer

        with Bag1Writer(path) as w:
            conns = {}
            for t, topic, msg, mt in records:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, mt, typestore=ts)
                w.write(conns[topic], t, ts.serialize_ros1(msg, mt))
    else:
        from rosbags.rosbag2 import Writer as Bag2Writer

        with Bag2Writer(path, version=9) as w:
            conns = {}
            for t, topic, msg, mt in records:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, mt, typestore=ts)
                w.write(conns[topic], t, ts.serialize_cdr(msg, mt))
    return path


def rewrite(src: Path, out: Path, change) -> Path:
    """A copy of the MCAP ``src`` in the same file order, each ROS 2 message (CDR, header first)
    replaced by ``change(topic, index, stamp_ns, log_time_ns)`` -> a list of (stamp_ns, log_time_ns):
    the message written once per pair, with that header.stamp and log time ([]: left out).
    ``index`` is the message's position among its topic's messages in the file."""
    from mcap.reader import make_reader

    with open(src, "rb") as f, open(out, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start(profile="ros2", library="holodex-tests")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        seen: dict[str, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas[schema.id])
            i = seen.get(channel.topic, 0)
            seen[channel.topic] = i + 1
            data = bytearray(msg.data)
            sec, nsec = struct.unpack_from("<iI", data, 4)
            for stamp, log_time in change(channel.topic, i, sec * S + nsec, msg.log_time):
                struct.pack_into("<iI", data, 4, stamp // S, stamp % S)
                w.add_message(channels[channel.id], log_time=log_time, data=bytes(data),
                              publish_time=log_time)
        w.finish()
    return out


def run_cli(argv, capsys):
    """``holodex ARGV`` in-process: (exit code, stdout, stderr), whitespace collapsed (rich wraps
    at 80 columns)."""
    from holodex_cli.cli import main

    try:
        main(argv)
        code = 0
    except SystemExit as e:
        code = e.code or 0
    out = capsys.readouterr()
    return code, " ".join(out.out.split()), " ".join(out.err.split())
