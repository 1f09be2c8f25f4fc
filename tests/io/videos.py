"""Code-built videos with KNOWN content, for the video ingest tests (needs PyAV).

Frame ``i`` is ``recordings.frame_rgb(i)`` (a flat colour encoding ``i``, read back with
``recordings.frame_number``), encoded small (64x48) at a low CRF so that the colour survives.
Recordings hold the joint states of ``recordings.Spec`` and either Foxglove ``CompressedVideo``
channels (protobuf or JSON) or nothing beside ``<recording>/<topic with dots>.mp4`` files.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
from mcap.writer import CompressionType, Writer

from tests.io.recordings import S, T0, Spec, _add_states, frame_rgb

ENCODERS = {"h264": "libx264", "h265": "libx265", "av1": "libsvtav1"}


@dataclass
class VideoCam:
    topic: str = "/cam_1/color/image_raw"
    rate: float = 30.0
    width: int = 64
    height: int = 48
    codec: str = "h264"
    gop: int = 10
    bframes: int = 0
    flavour: str = "foxglove"  # CompressedVideo as "foxglove" (protobuf) or "json"
    times: list[float] | None = None  # seconds after T0 of each frame (default: rate from 0)
    drop_first: int = 0  # leave out the first N encoded frames (no keyframe at the start)
    options: dict[str, str] = field(default_factory=dict)

    def frame_times(self, duration: float) -> list[float]:
        if self.times is not None:
            return list(self.times)
        return [i / self.rate for i in range(int(round(duration * self.rate)) + 1)]


def _options(cam: VideoCam) -> dict[str, str]:
    if cam.codec == "h264":
        opts = {"g": str(cam.gop), "bf": str(cam.bframes), "crf": "12", "preset": "veryfast"}
    elif cam.codec == "h265":
        opts = {"g": str(cam.gop), "bf": str(cam.bframes), "crf": "12", "preset": "ultrafast",
                "x265-params": f"log-level=none:keyint={cam.gop}:bframes={cam.bframes}"}
    else:
        opts = {"g": str(cam.gop), "crf": "20", "preset": "12"}
    return {**opts, **cam.options}


def encode(cam: VideoCam, duration: float) -> list[tuple[int, float, bytes, bool]]:
    """(frame number, time s, access unit, keyframe) in decode order, Annex B / AV1 OBUs."""
    ctx = av.CodecContext.create(ENCODERS[cam.codec], "w")
    ctx.width, ctx.height, ctx.pix_fmt = cam.width, cam.height, "yuv420p"
    ctx.time_base = Fraction(1, 1_000_000)
    ctx.framerate = Fraction(int(cam.rate), 1)
    ctx.options = _options(cam)
    times = cam.frame_times(duration)
    packets = []
    for i, t in enumerate(times):
        f = av.VideoFrame.from_ndarray(frame_rgb(i, cam.height, cam.width), format="rgb24")
        f.pts = int(round(t * 1e6))
        packets += ctx.encode(f)
    packets += ctx.encode(None)
    by_pts = {int(round(t * 1e6)): i for i, t in enumerate(times)}
    out = [(by_pts[p.pts], p.pts / 1e6, bytes(p), bool(p.is_keyframe)) for p in packets]
    return [o for o in out if o[0] >= cam.drop_first]


def write_video_recording(path: str | Path, spec: Spec, cams: list[VideoCam]) -> Path:
    """An MCAP with the joint states of ``spec`` and one CompressedVideo channel per camera."""
    from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap_protobuf.schema import register_schema

    path = Path(path)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="", library="holodex-tests")
        records: list[tuple[int, int, bytes]] = []
        _add_states(w, spec, records)
        for cam in cams:
            if cam.flavour == "json":
                sid = w.register_schema("foxglove.CompressedVideo", "jsonschema",
                                        json.dumps({"title": "foxglove.CompressedVideo"}).encode())
                cid = w.register_channel(cam.topic, "json", sid)
            else:
                cid = w.register_channel(cam.topic, "protobuf", register_schema(w, CompressedVideo))
            for _, t, data, _ in encode(cam, spec.duration):
                ns = T0 + int(round(t * S))
                if cam.flavour == "json":
                    msg = json.dumps({"timestamp": {"sec": ns // S, "nsec": ns % S}, "frame_id": "cam",
                                      "format": cam.codec, "data": base64.b64encode(data).decode()}).encode()
                else:
                    msg = CompressedVideo(timestamp=Timestamp(seconds=ns // S, nanos=ns % S), frame_id="cam",
                                          data=data, format=cam.codec).SerializeToString()
                records.append((ns, cid, msg))
        for seq, (log_time, channel, data) in enumerate(sorted(records, key=lambda r: r[0])):
            w.add_message(channel, log_time=log_time, data=data, publish_time=log_time, sequence=seq)
        w.finish()
    return path


def write_video_file(path: str | Path, cam: VideoCam, duration: float, *,
                     metadata: dict[str, str] | None = None, fmt_options: dict[str, Any] | None = None) -> Path:
    """``cam``'s frames as an MP4/MKV (time base 1 µs, pts from 0 as the frame times)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = av.open(str(path), "w", options=fmt_options or {})
    out.metadata.update(metadata or {})
    st = out.add_stream(ENCODERS[cam.codec], rate=int(cam.rate))
    st.width, st.height, st.pix_fmt = cam.width, cam.height, "yuv420p"
    st.codec_context.time_base = Fraction(1, 1_000_000)
    st.time_base = Fraction(1, 1_000_000)
    st.options = _options(cam)
    times = cam.frame_times(duration)
    for i, t in enumerate(times):
        f = av.VideoFrame.from_ndarray(frame_rgb(i, cam.height, cam.width), format="rgb24")
        f.pts, f.time_base = int(round(t * 1e6)), Fraction(1, 1_000_000)
        for p in st.encode(f):
            out.mux(p)
    for p in st.encode():
        out.mux(p)
    out.close()
    return path


def beside(recording: Path, topic: str) -> Path:
    """Where a rig puts ``topic``'s video for ``recording``: ``<recording>/<topic with dots>.mp4``."""
    return recording.with_suffix("") / (topic.strip("/").replace("/", ".") + ".mp4")


def expected(times_s: list[float], ticks_ns: np.ndarray) -> list[int]:
    """Frame number of the latest frame at or before each tick."""
    t = T0 + np.round(np.asarray(times_s) * S).astype(np.int64)
    return (np.searchsorted(t, ticks_ns, side="right") - 1).tolist()
