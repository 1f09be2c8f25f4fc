"""Parsing of ingest's repeatable text options into IngestConfig fields (UsageError on bad syntax)."""

from __future__ import annotations

from typing import Iterable

from holodex_cli.errors import UsageError

Crop = tuple[int, int, int, int]


def parse_cameras(values: Iterable[str]) -> dict[str, str | None]:
    """``TOPIC`` or ``TOPIC=NAME`` -> {topic: name or None}."""
    out: dict[str, str | None] = {}
    for v in values:
        topic, _, name = v.partition("=")
        if not topic:
            raise UsageError(f"--camera {v!r}: expected TOPIC or TOPIC=NAME")
        if topic in out:
            raise UsageError(f"--camera {topic} given twice")
        out[topic] = name or None
    return out


def parse_depth(values: Iterable[str]) -> dict[str, str]:
    """``TOPIC=CAMERA`` -> {depth topic: camera name}."""
    out: dict[str, str] = {}
    for v in values:
        topic, _, name = v.partition("=")
        if not topic or not name:
            raise UsageError(f"--depth {v!r}: expected TOPIC=CAMERA (the camera it belongs to)")
        if name in out.values():
            raise UsageError(f"--depth: camera {name} given two depth topics")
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
            raise UsageError(f"--crop {v!r}: {e} (or CAMERA=x,y,w,h)") from None
    return out
