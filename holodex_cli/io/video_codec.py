"""PyAV access and the few bitstream facts the video readers need without decoding.

Foxglove ``CompressedVideo`` carries one access unit per message: H.264/H.265 as Annex B (NAL
units after ``00 00 01`` start codes), AV1 as the low-overhead OBU format. Which messages are
keyframes (a decoder can start there) and which are disposable (no other frame references
them, so an unwanted one need not be decoded) is read from the NAL/OBU headers:

- H.264: keyframe = an IDR slice (NAL type 5); disposable = every slice has ``nal_ref_idc`` 0.
- H.265: keyframe = an IRAP slice (types 16-21); disposable = only sub-layer non-reference
  slices (even types below 16).
- AV1: keyframe = the temporal unit carries a sequence header OBU (encoders repeat it at each
  key frame; Foxglove requires it); never disposable.

``av`` is imported only here and only when a video is read (the optional ``video`` extra).
"""

from __future__ import annotations

from typing import Any, Iterator

import numpy as np

from holodex_cli.errors import InputError
from holodex_cli.extras import install_hint

# CompressedVideo ``format`` -> FFmpeg decoder name
DECODERS = {"h264": "h264", "h265": "hevc", "hevc": "hevc", "av1": "libdav1d", "vp9": "vp9"}
_FALLBACK = {"libdav1d": "av1"}  # FFmpeg's native AV1 decoder when dav1d is not built in
MISSING_AV = f"reading video needs PyAV: {install_hint('video')} (or pip install av)"


def require_av(path: object | None = None) -> Any:
    """The ``av`` module, or InputError naming the ``video`` extra."""
    try:
        import av
    except ImportError:
        raise InputError(MISSING_AV, path=path) from None
    return av


def codec_of(fmt: str) -> str | None:
    """Normalised codec of a CompressedVideo ``format`` string (``"h264"``, ``"h265"``, ...)."""
    f = fmt.strip().lower().replace(".", "").replace("-", "")
    if f in ("h264", "avc", "avc1", "x264"):
        return "h264"
    if f in ("h265", "hevc", "hvc1", "hev1", "x265"):
        return "h265"
    if f in ("av1", "av01"):
        return "av1"
    if f in ("vp9", "vp09"):
        return "vp9"
    return None


def open_decoder(codec: str, path: object | None = None, *, threads: int = 0) -> Any:
    """A PyAV decoder context for ``codec`` with frame+slice threads (``threads`` 0: automatic)."""
    av = require_av(path)
    name = DECODERS.get(codec, codec)
    try:
        ctx = av.CodecContext.create(name, "r")
    except Exception:  # noqa: BLE001 - the build lacks this decoder
        if name not in _FALLBACK:
            raise InputError(f"this PyAV build has no {codec} decoder", path=path) from None
        ctx = av.CodecContext.create(_FALLBACK[name], "r")
    configure_threads(ctx, threads)
    return ctx


def configure_threads(ctx: Any, threads: int = 0) -> None:
    ctx.thread_type = "AUTO"
    ctx.thread_count = threads


def _annexb_nals(data: bytes) -> Iterator[int]:
    """Offsets of the first header byte of each NAL unit of an Annex B buffer."""
    i, n = 0, len(data)
    while True:
        j = data.find(b"\x00\x00\x01", i)
        if j < 0 or j + 3 >= n:
            return
        yield j + 3
        i = j + 3


def _obus(data: bytes) -> Iterator[int]:
    """OBU types of an AV1 low-overhead bitstream temporal unit (stops at a malformed OBU)."""
    i, n = 0, len(data)
    while i < n:
        head = data[i]
        kind, ext, has_size = (head >> 3) & 0xF, (head >> 2) & 1, (head >> 1) & 1
        i += 1 + ext
        yield kind
        if not has_size:
            return
        size, shift = 0, 0
        while i < n:  # leb128
            b = data[i]
            i += 1
            size |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                break
        i += size


def frame_flags(data: bytes, codec: str) -> tuple[bool, bool]:
    """(keyframe, disposable) of one access unit (see the module doc)."""
    if codec == "h264":
        key, disposable, _ = h264_flags(data)
        return key, disposable
    if codec == "h265":
        types = [data[k] >> 1 & 0x3F for k in _annexb_nals(data)]
        slices = [t for t in types if t < 32]
        return any(16 <= t <= 21 for t in slices), bool(slices) and all(t < 16 and t % 2 == 0 for t in slices)
    if codec == "av1":
        return 1 in set(_obus(data)), False
    return False, False


def _ue(word: int, bit: int, nbits: int) -> tuple[int, int]:
    """One unsigned Exp-Golomb value at ``bit`` of the ``nbits``-bit big-endian ``word`` ->
    (value, next bit); value -1 when the code runs past the end."""
    rest = nbits - bit
    tail = word & ((1 << rest) - 1) if rest > 0 else 0
    zeros = rest - tail.bit_length()  # leading zero bits (all of them when tail is 0)
    end = bit + 2 * zeros + 1
    if tail == 0 or end > nbits:
        return -1, nbits
    return (tail >> (nbits - end)) - 1, end


def _h264_slice_type(data: bytes, k: int) -> int:
    """``slice_type`` of the slice NAL whose header byte is at ``k`` (-1 when unreadable)."""
    head = data[k + 1:k + 9]
    nbits = 8 * len(head)
    word = int.from_bytes(head, "big")
    _, bit = _ue(word, 0, nbits)  # first_mb_in_slice
    return _ue(word, bit, nbits)[0]


def h264_flags(data: bytes) -> tuple[bool, bool, bool]:
    """(keyframe, disposable, holds a B slice) of one H.264 access unit, in one pass."""
    key, refs, slices, b = False, False, False, False
    for k in _annexb_nals(data):
        head = data[k]
        t = head & 0x1F
        if t != 1 and t != 5:
            continue
        slices = True
        key = key or t == 5
        refs = refs or bool(head >> 5 & 3)
        b = b or _h264_slice_type(data, k) % 5 == 1
    return key, slices and not refs, b


def h264_has_b_slice(data: bytes) -> bool:
    """Whether an H.264 access unit holds a B slice (``slice_type`` 1 or 6)."""
    return h264_flags(data)[2]


def avcc_disposable(data: bytes, codec: str, length_size: int = 4) -> bool:
    """``frame_flags``' disposable for a container packet (length-prefixed NAL units, MP4/MKV)."""
    if codec not in ("h264", "h265"):
        return False
    i, n, slices = 0, len(data), []
    while i + length_size < n:
        size = int.from_bytes(data[i:i + length_size], "big")
        head = data[i + length_size]
        if codec == "h264" and (head & 0x1F) in (1, 5):
            slices.append((head >> 5 & 3) == 0)
        elif codec == "h265" and (head >> 1 & 0x3F) < 32:
            t = head >> 1 & 0x3F
            slices.append(t < 16 and t % 2 == 0)
        i += length_size + size
    return bool(slices) and all(slices)


def to_rgb(frame: Any) -> np.ndarray:
    """A decoded frame as (H, W, 3) uint8 RGB (the one conversion, done for kept frames only)."""
    return frame.to_ndarray(format="rgb24")
