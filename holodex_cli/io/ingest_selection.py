"""Which streams each recording of one ingest feeds into the dataset.

The first recording's topics are resolved from the options (auto-detection included) and fix
the dataset's cameras and stored image sizes; every later recording must carry the same topics
at a storable size. A later recording that cannot (a topic missing, empty or of another type,
another image size) is unusable: ``EpisodeUnusable`` skips it, the others are kept.
"""

from __future__ import annotations

import logging
from typing import Any, Iterator

from holodex_cli.errors import HolodexError, UsageError
from holodex_cli.io.dataset import CameraSpec
from holodex_cli.io.ingest_config import EpisodeUnusable, IngestConfig
from holodex_cli.io.recording import Recording
from holodex_cli.io.topics import Selection, select_topics

log = logging.getLogger(__name__)


def centre_square(region: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """The largest square in the middle of ``region`` (x, y, w, h): what `fit` crop stores."""
    x, y, w, h = region
    side = min(w, h)
    return x + (w - side) // 2, y + (h - side) // 2, side, side


def camera_specs(sel: Selection, cfg: IngestConfig) -> list[CameraSpec]:
    """The stored form of each selected camera (crop, then --size)."""
    unknown = [c for c in cfg.crop if c != "*" and c not in {cam.name for cam in sel.cameras}]
    if unknown:
        raise UsageError(f"`crop` for unknown camera {unknown[0]!r}; cameras: "
                         f"{', '.join(c.name for c in sel.cameras)}")
    specs = []
    for cam in sel.cameras:
        probe = sel.probes[cam.topic]
        crop = cfg.crop.get(cam.name, cfg.crop.get("*"))
        if crop is not None:
            from holodex_cli.imageops import check_crop  # (loads torch: only when cropping)

            try:
                check_crop(crop, probe.height, probe.width)
            except ValueError as e:
                raise UsageError(f"camera {cam.name}: {e}") from None
        h, w = (crop[3], crop[2]) if crop else (probe.height, probe.width)
        if cfg.size and h != w:
            if cfg.fit == "crop":
                crop = centre_square(crop or (0, 0, w, h))
            else:
                log.warning("camera %s: %dx%d frames are squashed to %dx%d (the aspect ratio "
                            "changes; `fit` crop keeps it)", cam.name, w, h, cfg.size, cfg.size)
        if cfg.size:
            h = w = cfg.size
        specs.append(CameraSpec(name=cam.name, topic=cam.topic, height=h, width=w,
                                source_height=probe.height, source_width=probe.width, crop=crop,
                                depth_topic=cam.depth_topic, encoding=probe.encoding))
    return specs


def selection_topics(sel: Selection) -> dict[str, Any]:
    """The manifest's ``topics`` field."""
    return {"cameras": {c.name: c.topic for c in sel.cameras},
            "depth": {c.name: c.depth_topic for c in sel.cameras if c.depth_topic},
            "state": sel.state, "command": sel.command}


def select_first(rec: Recording, cfg: IngestConfig) -> tuple[Selection, list[CameraSpec]]:
    """The first recording's streams, from the options; a fault here is the options' (an error)."""
    sel = select_topics(rec, cameras=cfg.cameras, depth=cfg.depth, no_depth=cfg.no_depth,
                        state=cfg.state, command=cfg.command)
    return sel, camera_specs(sel, cfg)


def _explicit(sel: Selection) -> dict[str, Any]:
    """The first episode's resolved topics, imposed on the others."""
    depth = {c.depth_topic: c.name for c in sel.cameras if c.depth_topic}
    return {"cameras": {c.topic: c.name for c in sel.cameras}, "depth": depth, "no_depth": not depth,
            "state": sel.state, "command": sel.command, "auto_command": False}


def _roles(sel: Selection) -> Iterator[tuple[str, str]]:
    for cam in sel.cameras:
        yield cam.topic, f"camera {cam.name}"
        if cam.depth_topic:
            yield cam.depth_topic, f"depth of camera {cam.name}"
    yield sel.state, "joint states"
    if sel.command:
        yield sel.command, "commands"


def _reason(e: HolodexError, rec: Recording) -> str:
    """An error's message without the recording's path (the skip entry names it)."""
    text = str(e).replace(f" in {rec.path}", "")
    prefix = f"{e.path}: "
    return text[len(prefix):] if e.path is not None and text.startswith(prefix) else text


def select_later(rec: Recording, first: Selection, specs: list[CameraSpec],
                 cfg: IngestConfig) -> Selection:
    """A later recording's streams: the first one's topics, stored at the same sizes."""
    topics = rec.topics()
    for topic, role in _roles(first):
        if topic not in topics or topics[topic].count == 0:
            listing = ", ".join(f"{t.name} ({t.count} msgs)" for t in topics.values()) or "none"
            raise EpisodeUnusable(f"no messages on {topic} ({role}), which the first recording has; "
                                  f"this recording's topics: {listing}", path=rec.path)
    try:
        sel = select_topics(rec, **_explicit(first))
        stored_specs = camera_specs(sel, cfg)
    except EpisodeUnusable:
        raise
    except HolodexError as e:  # e.g. a topic of another type, a first image that does not decode
        raise EpisodeUnusable(_reason(e, rec), path=rec.path) from None
    for cam, spec, stored in zip(sel.cameras, specs, stored_specs):
        p = sel.probes[cam.topic]
        if (stored.height, stored.width) != (spec.height, spec.width):
            raise EpisodeUnusable(f"camera {cam.name} is {p.width}x{p.height} here but "
                                  f"{spec.source_width}x{spec.source_height} in the first recording; "
                                  f"pass `size` S to store every episode at S x S", path=rec.path)
    return sel
