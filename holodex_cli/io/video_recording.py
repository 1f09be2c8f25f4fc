"""A recording whose video streams read like image topics: Foxglove ``CompressedVideo`` channels
inside it and video files beside it (see ``holodex_cli.io.video_files``).

Everything downstream (topic selection, the timing pass, alignment, the decode pass) sees
ordinary raw-image topics. The timing pass reads no pixels: a CompressedVideo message keeps its
own ``timestamp``; a file frame is one message stamped ``offset + pts``. Before the decode pass
``prepare_decode`` says which messages the kept ticks use; ``messages`` then decodes exactly
those (``GopDecoder``: from the keyframe before each, forward) and hands them out as
:class:`DecodedFrame` payloads still in the decoder's YUV, so the RGB conversion runs for kept
frames only, on the caller's worker threads.
"""

from __future__ import annotations

import base64
import heapq
import json
import logging
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Collection, Iterator

import numpy as np

from holodex_cli.errors import InputError, UsageError
from holodex_cli.io.images import ImageDecodeError
from holodex_cli.io.messages import RAW_IMAGE, normalise_type
from holodex_cli.io.recording import RawMessage, Recording, ReadStats, TopicInfo, Truncation, UndecodableTopic
from holodex_cli.io.run_ahead import run_ahead
from holodex_cli.io.video_codec import codec_of, frame_flags, h264_flags, open_decoder, to_rgb
from holodex_cli.io.video_config import METADATA_RECORD, VideoConfig
from holodex_cli.io.video_decode import GopDecoder, Packet
from holodex_cli.io.video_files import VideoTrack, find_videos

log = logging.getLogger(__name__)

VIDEO_TYPES = ("foxglove.CompressedVideo", "foxglove_msgs/CompressedVideo")
_STAMP = struct.Struct("<q")
S = 1_000_000_000


def is_video_type(type_name: str | None) -> bool:
    return normalise_type(type_name or "") in VIDEO_TYPES


class VideoTopicInfo(TopicInfo):
    """A video stream, read as raw RGB images."""

    @property
    def kind(self) -> str | None:
        return RAW_IMAGE


@dataclass
class DecodedFrame:
    """The payload of a decode-pass video message: the decoded frame, or why there is none."""

    frame: Any | None
    error: str = ""


def _field(msg: Any, name: str) -> Any:
    return msg.get(name) if isinstance(msg, dict) else getattr(msg, name, None)


def _payload(msg: Any) -> bytes:
    data = _field(msg, "data")
    if isinstance(data, str):  # JSON carries bytes as base64
        return base64.b64decode(data)
    return bytes(data) if data is not None else b""


def _raw_image(rgb: np.ndarray, stamp: int) -> dict[str, Any]:
    h, w = rgb.shape[:2]
    return {"timestamp": {"sec": stamp // S, "nsec": stamp % S}, "width": w, "height": h,
            "encoding": "rgb8", "step": 3 * w, "data": rgb}


def recording_span(rec: Recording) -> tuple[int, int] | None:
    """(first, last) log time of the recording: MCAP statistics, else a pass over its messages."""
    if rec.format == "mcap" and rec.truncation is None:
        try:
            from mcap.reader import make_reader

            with open(rec.path, "rb") as f:
                stats = make_reader(f).get_summary().statistics  # type: ignore[union-attr]
            if stats is not None and stats.message_count:
                return int(stats.message_start_time), int(stats.message_end_time)
        except Exception:  # noqa: BLE001 - no usable summary: read the log times instead
            pass
    lo = hi = None
    for m in rec.messages(list(rec.topics())):
        lo = m.log_time if lo is None else min(lo, m.log_time)
        hi = m.log_time if hi is None else max(hi, m.log_time)
    return None if lo is None else (lo, hi)


class VideoRecording(Recording):
    """``base`` plus its video streams (see the module doc)."""

    def __init__(self, base: Recording, files: dict[str, Path], cfg: VideoConfig):
        # (no Recording.__init__: truncation and stats are the base's)
        self.base, self.cfg = base, cfg
        self.path = base.path
        self.format = base.format
        self._decoders: dict[str, Callable[[bytes], Any]] = {}
        self._undecodable: dict[str, str] = {}
        self._plan: dict[str, set[int]] | None = None
        self._probes: dict[str, dict[str, Any]] = {}
        self._codecs: dict[str, str] = {}
        self.in_recording = [t for t, i in base.topics().items() if is_video_type(i.type)]
        self.tracks = {t: VideoTrack.probe(t, p, salvage=base.salvage) for t, p in files.items()}
        for track in self.tracks.values():  # salvaged: the episode is lossy, like a truncated recording
            if track.truncated and base.truncation is None:
                size = track.path.stat().st_size
                base.truncation = Truncation(size, size, len(track.pts), f"video {track.path}: {track.truncated}")
        self.report: dict[str, dict[str, Any]] = {t: {"source": "CompressedVideo messages",
                                                      "time": "message timestamp"} for t in self.in_recording}
        self._offsets: dict[str, int] = {}
        if self.tracks:
            self._resolve_offsets()

    # -- the base's state ----------------------------------------------------------------------
    salvage = property(lambda self: self.base.salvage, lambda self, v: setattr(self.base, "salvage", v))
    truncation = property(lambda self: self.base.truncation,
                          lambda self, v: setattr(self.base, "truncation", v))

    @property
    def stats(self) -> ReadStats:  # type: ignore[override]
        return self.base.stats

    @property
    def size_bytes(self) -> int:
        return self.base.size_bytes

    @property
    def files(self) -> list[Path]:
        return [*self.base.files, *(t.path for t in self.tracks.values())]

    def metadata(self) -> dict[str, dict[str, str]]:
        md = self.base.metadata()
        if self.report:
            md[METADATA_RECORD] = {t: json.dumps(r, sort_keys=True) for t, r in self.report.items()}
        return md

    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for name, info in self.base.topics().items():
            out[name] = VideoTopicInfo(info.name, info.type, info.encoding, info.count) \
                if name in self.in_recording else info
        for name, track in self.tracks.items():
            out[name] = VideoTopicInfo(name, f"video file ({track.codec})", track.path.suffix.lstrip("."),
                                       len(track.pts))
        return out

    def close(self) -> None:
        self.base.close()

    # -- frame times of files --------------------------------------------------------------------
    def _resolve_offsets(self) -> None:
        span = recording_span(self.base)
        explicit = self.cfg.offset_ns()
        for topic, track in self.tracks.items():
            if explicit is not None:
                ns, relative = explicit
                if relative and span is None:
                    raise UsageError(f"`video_offset` {self.cfg.offset} is relative to the recording's "
                                     f"start, and {self.path} has no messages")
                offset, rule = (span[0] + ns if relative else ns), "`video_offset`"  # type: ignore[index]
            elif track.base_stamp is not None:
                offset, rule = track.base_stamp[1], f"metadata ({track.base_stamp[0]})"
            elif span is not None:
                offset, rule = span[0], "recording start"
            else:
                raise UsageError(f"{track.path}: no time for the video's frames: it has no base-stamp "
                                 f"tag and the recording no messages; pass `video_offset`")
            self._offsets[topic] = offset
            r = {"source": "file", "file": str(track.path), "offset_rule": rule, "offset_ns": int(offset),
                 "duration_s": round(track.duration_ns / S, 3), **track.info}
            if track.truncated:
                r["truncated"] = track.truncated
            if span is not None:
                rec_s = (span[1] - span[0]) / S
                r["recording_span_s"] = round(rec_s, 3)
                if abs(track.duration_ns / S - rec_s) > self.cfg.tolerance_s:
                    r["duration_mismatch"] = (f"video lasts {track.duration_ns / S:.3f} s, the recording "
                                              f"{rec_s:.3f} s (tolerance {self.cfg.tolerance_s:g} s)")
                    log.warning("%s: %s", track.path, r["duration_mismatch"])
            self.report[topic] = r

    # -- reading -------------------------------------------------------------------------------
    def prepare_decode(self, needs: dict[str, Collection[int]]) -> None:
        """The next ``messages`` pass decodes these video messages (topic -> ordinals)."""
        video = set(self.in_recording) | set(self.tracks)
        self._plan = {t: set(o) for t, o in needs.items() if t in video}

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        plan, self._plan = self._plan, None
        topics = list(topics)
        base_topics = [t for t in topics if t not in self.tracks]
        its: list[Iterator[RawMessage]] = []
        plan = plan or {}
        # video streams to decode: several go one per thread with one decoder thread each
        # (run_ahead); a CompressedVideo stream then reads the recording on its own (cheap next
        # to decoding), where the reader allows it
        in_recording = [t for t in base_topics if t in plan] if self.base.concurrent_reads else []
        files = [t for t in topics if t in self.tracks and plan.get(t) is not None]
        apart = set(in_recording + files) if len(in_recording) + len(files) > 1 else set()
        one = self.cfg.threads or 1  # decoder threads of a stream decoded apart
        for t in in_recording if apart else []:
            its.append(run_ahead(lambda t=t: self._base_messages([t], {t: plan[t]}, one),
                                 name=f"decode {t}"))
        rest = [t for t in base_topics if t not in apart]
        if rest:
            its.append(self._base_messages(rest, {t: plan[t] for t in rest if t in plan},
                                           self.cfg.threads))
        for t in (t for t in topics if t in self.tracks):
            its.append(run_ahead(lambda t=t: self._track_messages(t, plan[t], one), name=f"decode {t}")
                       if t in apart else self._track_messages(t, plan.get(t), self.cfg.threads))
        try:
            if len(its) == 1:
                yield from its[0]
            elif its:
                yield from heapq.merge(*its, key=lambda m: m.log_time)
        finally:  # stops the run-ahead threads when the reader stops early
            for it in its:
                close = getattr(it, "close", None)
                if close is not None:
                    close()

    def _codec(self, topic: str, msg: Any) -> str:
        if topic not in self._codecs:
            fmt = str(_field(msg, "format") or "")
            codec = codec_of(fmt)
            if codec is None:
                raise UndecodableTopic(f"unsupported CompressedVideo format {fmt!r} (h264, h265, av1, vp9)")
            self._codecs[topic] = codec
            self.report.setdefault(topic, {})["codec"] = codec
        return self._codecs[topic]

    def _base_messages(self, topics: list[str], plan: dict[str, set[int]], threads: int
                       ) -> Iterator[RawMessage]:
        decoders: dict[str, GopDecoder] = {}
        log_times: dict[str, dict[int, int]] = {t: {} for t in plan}
        done: dict[str, set[int]] = {t: set() for t in plan}
        for m in self.base.messages(topics):
            wanted = plan.get(m.topic)
            if wanted is None:
                yield m
                continue
            msg = self.base.decode(m)
            codec = self._codec(m.topic, msg)
            dec = decoders.get(m.topic)
            if dec is None:
                dec = decoders[m.topic] = GopDecoder(open_decoder(codec, self.path, threads=threads),
                                                     wanted)
            data = _payload(msg)
            if codec == "h264":  # (one pass over the NAL units: flags and the B-slice check)
                key, disposable, b_slice = h264_flags(data)
            else:
                (key, disposable), b_slice = frame_flags(data, codec), False
            if b_slice and not key:
                raise InputError(f"topic {m.topic}: message {m.ordinal} holds a B-frame; CompressedVideo "
                                 f"cannot carry B-frames (one frame per message, in display order): "
                                 f"re-encode without them (x264: bframes=0)", path=self.path)
            if m.ordinal in wanted:
                log_times[m.topic][m.ordinal] = m.log_time
            for o, frame in dec.push(Packet(m.ordinal, data, key, disposable)):
                done[m.topic].add(o)
                yield RawMessage(m.topic, log_times[m.topic].get(o, m.log_time), o, DecodedFrame(frame))
        for topic, wanted in plan.items():
            dec = decoders.get(topic)
            for o, frame in (dec.flush() if dec else []):
                done[topic].add(o)
                yield RawMessage(topic, log_times[topic].get(o, 0), o, DecodedFrame(frame))
            for o in sorted(wanted - done[topic]):
                why = dec.failed.get(o, "the decoder gave no frame") if dec else "not in the recording"
                yield RawMessage(topic, log_times[topic].get(o, 0), o, DecodedFrame(None, why))

    def _track_messages(self, topic: str, wanted: set[int] | None, threads: int) -> Iterator[RawMessage]:
        track = self.tracks[topic]
        times = self._offsets[topic] + track.pts_ns
        if wanted is None:  # the timing pass: one stamped message per frame
            for k, t in enumerate(times.tolist()):
                yield RawMessage(topic, t, k, _STAMP.pack(t))
            return
        for o, frame, why in track.decode(wanted, threads):
            yield RawMessage(topic, int(times[o]), o, DecodedFrame(frame, why))

    def _make_decoder(self, topic: str) -> Callable[[bytes], Any]:
        if topic in self.tracks:
            def stamp(data: bytes) -> dict[str, Any]:
                t = _STAMP.unpack(data[:8])[0]
                return {"timestamp": {"sec": t // S, "nsec": t % S}}
            return stamp
        return self.base.decoder(topic)

    def decode(self, msg: RawMessage) -> Any:
        if isinstance(msg.data, DecodedFrame):
            got, msg.data = msg.data, None  # type: ignore[assignment]  (free the frame once converted)
            if got.frame is None:
                where = self.tracks[msg.topic].path.name if msg.topic in self.tracks else "the recording"
                raise ImageDecodeError(f"video frame {msg.ordinal} of {where} cannot be decoded: {got.error}")
            return _raw_image(to_rgb(got.frame), msg.log_time)
        if msg.topic in self.tracks or msg.topic in self.in_recording:
            return self._probe(msg.topic)
        return self.base.decode(msg)

    def _probe(self, topic: str) -> dict[str, Any]:
        """Outside the decode pass a video message stands for its stream: its first decodable
        frame (what size probes and ``inspect`` need)."""
        if topic not in self._probes:
            self._probes[topic] = self._first_frame(topic)
        return self._probes[topic]

    def _first_frame(self, topic: str) -> dict[str, Any]:
        if topic in self.tracks:
            track = self.tracks[topic]
            start = int(self._offsets[topic] + track.pts_ns[0])
            for _, frame, _why in track.decode(set(range(min(len(track.pts), 600)))):
                if frame is not None:
                    return _raw_image(to_rgb(frame), start)
            raise UndecodableTopic(f"no frame of {track.path} decodes")
        it = self.base.messages([topic])
        dec = None
        try:
            for m in it:
                msg = self.base.decode(m)
                codec = self._codec(topic, msg)
                data = _payload(msg)
                key, _ = frame_flags(data, codec)
                if dec is None and not key:
                    continue
                dec = dec or GopDecoder(open_decoder(codec, self.path), ())
                dec.wanted.add(m.ordinal)
                got = dec.push(Packet(m.ordinal, data, key)) or dec.flush()
                if got:
                    return _raw_image(to_rgb(got[0][1]), m.log_time)
                if m.ordinal > 600:
                    break
        finally:
            close = getattr(it, "close", None)
            if close:
                close()
        raise UndecodableTopic("no keyframe that decodes in its first messages")


def with_video(rec: Recording, cfg: VideoConfig | None = None) -> Recording:
    """``rec`` wrapped when it has video streams (in it or beside it), else ``rec`` itself."""
    cfg = cfg or VideoConfig()
    files = find_videos(rec.path, cfg)
    if not files and not any(is_video_type(i.type) for i in rec.topics().values()):
        return rec
    return VideoRecording(rec, files, cfg)
