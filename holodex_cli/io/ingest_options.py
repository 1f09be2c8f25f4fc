"""Parsing of ingest's repeatable text options into IngestConfig fields (UsageError on bad syntax)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Iterable

from holodex_cli.errors import InputError, UsageError

if TYPE_CHECKING:
    from holodex_cli.io.ingest import IngestConfig

Crop = tuple[int, int, int, int]
MAX_HZ = 1000.0  # far above any camera; a higher rate only multiplies duplicate frames
MAX_TOLERANCE_S = 3600.0
MAX_SIZE = 4096
MAX_TICKS = 20_000_000  # per episode (46 days at 5 Hz): beyond that a clock is corrupt


FITS = ("crop", "squash")  # IngestConfig.fit


def check_bounds(cfg: "IngestConfig") -> None:
    """UsageError (exit 3) for an option outside its documented range."""
    def finite(x: Any) -> bool:
        return isinstance(x, (int, float)) and math.isfinite(x)

    if not (finite(cfg.hz) and 0 < cfg.hz <= MAX_HZ):
        raise UsageError(f"`hz` must be > 0 and at most {MAX_HZ:g} Hz, got {cfg.hz}")
    if cfg.skip < 1:
        raise UsageError(f"`skip` must be >= 1, got {cfg.skip}")
    if cfg.state_sync not in ("linear", "nearest"):
        raise UsageError(f"`state_sync` must be linear or nearest, got {cfg.state_sync!r}")
    if cfg.time_source not in ("auto", "header", "log"):
        raise UsageError(f"`time_source` must be auto, header or log, got {cfg.time_source!r}")
    if cfg.fit not in FITS:
        raise UsageError(f"`fit` must be one of {', '.join(FITS)}, got {cfg.fit!r}")
    if cfg.size is not None and not 0 < cfg.size <= MAX_SIZE:
        raise UsageError(f"`size` must be > 0 and at most {MAX_SIZE}, got {cfg.size}")
    if cfg.tolerance is not None and not (finite(cfg.tolerance) and 0 < cfg.tolerance <= MAX_TOLERANCE_S):
        raise UsageError(f"`tolerance` must be > 0 seconds and at most {MAX_TOLERANCE_S:g}, "
                         f"got {cfg.tolerance}")
    if not (finite(cfg.min_motion) and cfg.min_motion >= 0):
        raise UsageError(f"`min_motion` must be >= 0 (and finite), got {cfg.min_motion}")


def check_span(streams: list, hz: float, path: Any) -> None:
    """InputError when the streams' common span holds more than MAX_TICKS ticks at ``hz``."""
    if not streams or any(len(s) == 0 for s in streams):
        return
    start, end = max(int(s[0]) for s in streams), min(int(s[-1]) for s in streams)
    ticks = (end - start) / 1e9 * hz
    if ticks > MAX_TICKS:
        raise InputError(f"the streams overlap for {(end - start) / 1e9:.4g} s, {ticks:.3g} ticks at "
                         f"{hz:g} Hz (more than {MAX_TICKS}); a message time is implausible (a "
                         f"corrupt clock?): try `time_source` log or header", path=path)


def parse_cameras(values: Iterable[str]) -> dict[str, str | None]:
    """``TOPIC`` or ``TOPIC=NAME`` -> {topic: name or None}."""
    out: dict[str, str | None] = {}
    for v in values:
        topic, _, name = v.partition("=")
        if not topic:
            raise UsageError(f"`camera` {v!r}: expected TOPIC or TOPIC=NAME")
        if topic in out:
            raise UsageError(f"`camera_topic` {topic} given twice")
        out[topic] = name or None
    return out


def parse_depth(values: Iterable[str]) -> dict[str, str]:
    """``TOPIC=CAMERA`` -> {depth topic: camera name}."""
    out: dict[str, str] = {}
    for v in values:
        topic, _, name = v.partition("=")
        if not topic or not name:
            raise UsageError(f"`depth` {v!r}: expected TOPIC=CAMERA (the camera it belongs to)")
        if name in out.values():
            raise UsageError(f"`depth`: camera {name} given two depth topics")
        out[topic] = name
    return out


def parse_crops(values: Iterable[str]) -> dict[str, Crop]:
    """``x,y,w,h`` (every camera) or ``CAMERA=x,y,w,h`` -> {camera or "*": crop}."""
    out: dict[str, Crop] = {}
    for v in values:
        from holodex_cli.imageops import parse_crop  # (loads torch: only when cropping)

        name, sep, box = v.rpartition("=")
        key = name if sep else "*"
        try:
            out[key] = parse_crop(box)
        except ValueError as e:
            raise UsageError(f"`crop` {v!r}: {e} (or CAMERA=x,y,w,h)") from None
    return out
