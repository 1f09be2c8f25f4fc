"""Video files beside a recording: where they are, what their frames' times are, and decoding.

Some rigs write each camera as an MP4 in a folder named after the recording,
``<recording>/<topic with dots>.mp4`` (``cam_1.color.image_raw.mp4`` is ``/cam_1/color/image_raw``);
``--video CAMERA=FILE`` names others. A frame's time is ``offset + pts``; the offset comes from
(in order): ``--video-offset`` when given, the file's base-stamp tag (``BASE_STAMP_KEYS``, in ns,
seconds or ISO 8601), or the recording's start. Which rule was used is recorded.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from holodex_cli.errors import InputError
from holodex_cli.io.video_codec import avcc_disposable, configure_threads, require_av
from holodex_cli.io.video_config import VIDEO_SUFFIXES, VideoConfig
from holodex_cli.io.video_decode import GopDecoder, Packet

log = logging.getLogger(__name__)

BASE_STAMP_KEYS = ("base_stamp", "base_stamp_ns", "start_stamp", "start_time_ns", "recording_start")
_CODECS = {"h264": "h264", "hevc": "h265", "av1": "av1", "libdav1d": "av1", "vp9": "vp9"}


def topic_of_file(path: Path) -> str:
    return "/" + "/".join(p for p in path.stem.split(".") if p)


def topic_of_camera(camera: str) -> str:
    return camera if camera.startswith("/") else "/" + camera


def find_videos(recording: Path, cfg: VideoConfig) -> dict[str, Path]:
    """topic -> video file: the auto-detected folder's files, then ``cfg.files`` (which win)."""
    out: dict[str, Path] = {}
    folder = recording.with_suffix("") if recording.is_file() else recording
    if cfg.auto and folder.is_dir() and folder != recording.parent:
        for p in sorted(folder.iterdir()):
            if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
                out[topic_of_file(p)] = p
    for camera, file in cfg.files.items():
        p = Path(file)
        if not p.is_file():
            raise InputError("no such video file (from `video`)", path=p)
        out[topic_of_camera(camera)] = p
    return out


def parse_stamp(text: str) -> int | None:
    """A base-stamp tag value -> ns: integer ns (16+ digits), seconds, or ISO 8601; else None."""
    t = str(text).strip()
    if t.isdigit() and len(t) >= 16:
        return int(t)
    try:
        return int(round(float(t) * 1e9))
    except ValueError:
        pass
    try:
        d = datetime.fromisoformat(t.replace("Z", "+00:00"))
    except ValueError:
        return None
    return int(round(d.timestamp() * 1e6)) * 1000


@dataclass
class VideoTrack:
    """The first video stream of one file, probed by demuxing (no decoding)."""

    topic: str
    path: Path
    codec: str
    width: int
    height: int
    pts: np.ndarray  # int64, sorted presentation timestamps (time-base units): frame ordinal = index
    pts_ns: np.ndarray  # the same in ns from the stream's zero
    keyframes: int
    base_stamp: tuple[str, int] | None  # (tag, ns) from the file's metadata
    truncated: str | None = None  # why the readable packets end early
    info: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def probe(cls, topic: str, path: Path, *, salvage: bool = False) -> "VideoTrack":
        av = require_av(path)
        try:
            container = av.open(str(path))
        except (av.FFmpegError, OSError) as e:
            raise InputError(f"cannot open video ({_why(e)}); a truncated MP4 loses its index "
                             f"(moov): re-mux it, or record to MKV", path=path) from None
        with container:
            if not container.streams.video:
                raise InputError("no video stream in this file", path=path)
            st = container.streams.video[0]
            tb = st.time_base
            pts, keys, truncated = [], 0, None
            try:
                for pkt in container.demux(st):
                    if pkt.size == 0 or pkt.pts is None:
                        continue
                    pts.append(int(pkt.pts))
                    keys += bool(pkt.is_keyframe)
            except (av.FFmpegError, OSError) as e:
                truncated = f"unreadable after {len(pts)} frames ({_why(e)})"
            tags = {k.lower(): v for k, v in {**container.metadata, **st.metadata}.items()}
            base = next(((k, parse_stamp(tags[k])) for k in BASE_STAMP_KEYS
                         if k in tags and parse_stamp(tags[k]) is not None), None)
            duration = container.duration  # AV_TIME_BASE (µs) from the header, when the muxer wrote it
            ctx = st.codec_context
            codec = _CODECS.get(ctx.name, ctx.name)
            width, height = int(ctx.width), int(ctx.height)
        if not pts:
            raise InputError(f"video holds no readable frame{' (' + truncated + ')' if truncated else ''}",
                             path=path)
        p = np.unique(np.asarray(pts, np.int64))
        ns = p * 1_000_000_000 * tb.numerator // tb.denominator
        track = cls(topic, path, codec, width, height, p, ns.astype(np.int64), keys,
                    None if base is None else (base[0], int(base[1])))
        step = np.diff(ns)
        if duration and len(ns) >= 2 and truncated is None:
            header_s, last_s = duration / 1e6, (ns[-1] - ns[0] + np.median(step)) / 1e9
            if header_s - last_s > max(1.0, 3 * np.median(step) / 1e9):
                truncated = f"frames end at {last_s:.3f} s, the header says {header_s:.3f} s"
        if truncated:
            if not salvage:
                raise InputError(f"video is truncated or damaged: {truncated}; pass `salvage` to use "
                                 f"its readable frames", path=path)
            log.warning("%s: video truncated: %s; using its readable frames (`salvage`)", path, truncated)
            track.truncated = truncated
        track.info = {"frames": int(len(p)), "keyframes": keys, "codec": codec,
                      "fps": round(1e9 / float(np.median(step)), 3) if len(step) else None,
                      "variable_frame_rate": bool(len(step) and (step.max() - step.min()) > 0.1 * np.median(step))}
        return track

    @property
    def duration_ns(self) -> int:
        step = int(np.median(np.diff(self.pts_ns))) if len(self.pts_ns) >= 2 else 0
        return int(self.pts_ns[-1] - self.pts_ns[0]) + step

    def decode(self, wanted: set[int], threads: int = 0) -> Iterator[tuple[int, Any | None, str]]:
        """(ordinal, frame, "") for each wanted frame in presentation order, (ordinal, None, why)
        for one that cannot be decoded."""
        av = require_av(self.path)
        key_of = {int(self.pts[o]): o for o in wanted}
        with av.open(str(self.path)) as container:
            st = container.streams.video[0]
            ctx = st.codec_context
            configure_threads(ctx, threads)
            extradata = bytes(ctx.extradata or b"")
            size = _length_size(extradata, self.codec)
            dec = GopDecoder(ctx, key_of)
            seen: set[int] = set()
            try:
                for pkt in container.demux(st):
                    if pkt.size == 0 or pkt.pts is None:
                        continue
                    key = int(pkt.pts)
                    disposable = (key not in key_of and not pkt.is_keyframe
                                  and avcc_disposable(bytes(pkt), self.codec, size))
                    for k, frame in dec.push(Packet(key, pkt, bool(pkt.is_keyframe), disposable)):
                        seen.add(k)
                        yield key_of[k], frame, ""
            except (av.FFmpegError, OSError) as e:
                log.warning("%s: video unreadable from here on (%s)", self.path, _why(e))
            for k, frame in dec.flush():
                seen.add(k)
                yield key_of[k], frame, ""
            for k, o in key_of.items():
                if k not in seen:
                    yield o, None, dec.failed.get(k, "the file ends before it")


def _length_size(extradata: bytes, codec: str) -> int:
    """NAL length-prefix size of a container's packets (avcC / hvcC)."""
    if codec == "h264" and len(extradata) > 4 and extradata[0] == 1:
        return (extradata[4] & 3) + 1
    if codec == "h265" and len(extradata) > 21 and extradata[0] == 1:
        return (extradata[21] & 3) + 1
    return 4


def _why(e: BaseException) -> str:
    return (getattr(e, "strerror", None) or str(e) or type(e).__name__).strip()
