"""Decode only the frames that kept ticks need from an inter-frame video stream.

Packets arrive in decode order. Those after the last keyframe are held back (compressed, a GOP
at most) until a wanted frame arrives: then the held ones and it are fed to the decoder, i.e.
decoding restarts at the keyframe before the wanted frame and runs forward. Packets after the
last wanted frame of a GOP are never decoded, nor are disposable ones (no frame references
them) that nobody wants; decoded frames stay in the decoder's YUV until the caller converts the
wanted ones. A wanted frame before the stream's first keyframe cannot be decoded and is
reported as failed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Collection


@dataclass
class Packet:
    key: int  # presentation key (pts) handed to the decoder; the frame comes back with it
    data: Any  # bytes of one access unit, or a demuxed av.Packet (keeps its own pts/dts)
    keyframe: bool
    disposable: bool = False  # no other frame references it


class GopDecoder:
    """Feed packets in decode order with ``push``; get (key, frame) of the wanted frames back."""

    def __init__(self, ctx: Any, wanted: Collection[int]):
        self.ctx = ctx
        self.wanted = set(wanted)
        self.failed: dict[int, str] = {}  # wanted key -> why it has no frame
        self.decoded = 0  # packets fed to the decoder
        self.skipped = 0  # packets never decoded
        self._held: list[Packet] = []
        self._started = False
        self._last_error: str | None = None

    def push(self, p: Packet) -> list[tuple[int, Any]]:
        want = p.key in self.wanted
        if p.keyframe:
            self.skipped += len(self._held)
            self._held = [p]
            self._started = True
        elif not self._started:
            self.skipped += 1
            if want:
                self.failed[p.key] = "it precedes the stream's first keyframe"
            return []
        elif want or not p.disposable:
            self._held.append(p)
        else:
            self.skipped += 1
        if not want:
            return []
        out: list[tuple[int, Any]] = []
        for q in self._held:
            out += self._feed(q)
        self._held = []
        return out

    def flush(self) -> list[tuple[int, Any]]:
        """The frames still inside the decoder (its reordering / threading delay)."""
        self.skipped += len(self._held)
        self._held = []
        if not self._started:
            return []
        return self._feed(None)

    def _feed(self, p: Packet | None) -> list[tuple[int, Any]]:
        import av

        if p is None:
            pkt = None
        elif isinstance(p.data, av.Packet):
            pkt = p.data
        else:
            pkt = av.Packet(bytes(p.data))
            pkt.pts = pkt.dts = p.key
        if pkt is not None:
            self.decoded += 1
        try:
            frames = self.ctx.decode(pkt)
        except (av.FFmpegError, ValueError) as e:  # a damaged access unit
            self._last_error = f"{type(e).__name__}: {e}"
            if p is not None and p.key in self.wanted:
                self.failed[p.key] = f"the decoder rejects it ({self._last_error})"
            return []
        return [(f.pts, f) for f in frames if f.pts in self.wanted]
