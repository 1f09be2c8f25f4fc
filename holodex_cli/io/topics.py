"""Which topics feed the dataset: cameras (with attached depth), the state and the command.

Explicit choices are checked against the recording; the rest is auto-detected when that is
unambiguous, otherwise a UsageError lists the candidates. Camera names default to the topic's
first path component (``/cam_1/color/image_raw/compressed`` -> ``cam_1``), made unique on clashes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Mapping

from holodex_cli.errors import InputError, UsageError
from holodex_cli.io.images import decode_image, image_encoding, is_depth
from holodex_cli.io.messages import IMAGE_KINDS, JOINT_STATE, to_image
from holodex_cli.io.recording import Recording, TopicInfo, UndecodableTopic

IMAGE_TYPES = "sensor_msgs/Image, sensor_msgs/CompressedImage, foxglove.RawImage, foxglove.CompressedImage"


@dataclass
class ImageProbe:
    """What the first message of an image topic holds."""

    topic: str
    encoding: str  # rgb8, jpeg, 16UC1, ...
    height: int
    width: int
    depth: bool


@dataclass
class Camera:
    name: str
    topic: str
    depth_topic: str | None = None


@dataclass
class Selection:
    cameras: list[Camera]
    state: str
    command: str | None = None
    probes: dict[str, ImageProbe] = field(default_factory=dict)

    @property
    def image_topics(self) -> list[str]:
        return [c.topic for c in self.cameras] + [c.depth_topic for c in self.cameras if c.depth_topic]

    @property
    def topics(self) -> list[str]:
        return self.image_topics + [self.state] + ([self.command] if self.command else [])


def _listing(topics: Mapping[str, TopicInfo]) -> str:
    return ", ".join(f"{t.name} ({t.type or '?'}, {t.count} msgs)" for t in topics.values()) or "none"


def first_component(topic: str) -> str:
    parts = [p for p in topic.split("/") if p]
    return parts[0] if parts else "camera"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "camera"


LEROBOT_IMAGE_PREFIX = "observation.images."  # a LeRobot camera feature: named after the rest


def _name_parts(topic: str) -> list[str]:
    if "/" not in topic and topic.startswith(LEROBOT_IMAGE_PREFIX) and len(topic) > len(LEROBOT_IMAGE_PREFIX):
        return [_safe(topic[len(LEROBOT_IMAGE_PREFIX):])]
    return [_safe(p) for p in topic.split("/") if p] or ["camera"]


def camera_names(topics: list[str]) -> list[str]:
    """Default names: the first path component, or more components where those clash."""
    parts = [_name_parts(t) for t in topics]
    names = [p[0] for p in parts]
    for depth in range(2, max((len(p) for p in parts), default=1) + 1):
        clashes = {n for n in names if names.count(n) > 1}
        if not clashes:
            break
        names = ["_".join(p[:depth]) if n in clashes else n for n, p in zip(names, parts)]
    seen: dict[str, int] = {}
    out = []
    for n in names:  # identical topics paths cannot clash, but be safe
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}_{seen[n]}")
    return out


def probe_images(rec: Recording, topics: list[str]) -> dict[str, ImageProbe]:
    """Decode the first message of each image topic: size, encoding, colour or depth."""
    out: dict[str, ImageProbe] = {}
    infos = rec.topics()
    for topic, raw in rec.first_messages(topics).items():
        try:
            msg = to_image(infos[topic].kind, rec.decode(raw))
            pixels = decode_image(msg)
        except UndecodableTopic as e:
            raise InputError(f"topic {topic} cannot be decoded: {e}", path=rec.path) from None
        except ValueError as e:
            raise InputError(f"topic {topic}: first image does not decode: {e}", path=rec.path) from None
        out[topic] = ImageProbe(topic, image_encoding(msg), int(pixels.shape[0]), int(pixels.shape[1]),
                                is_depth(msg) or pixels.dtype.kind == "f")
    return out


def _check_topic(topics: Mapping[str, TopicInfo], topic: str, kinds: tuple[str, ...], what: str,
                 rec: Recording) -> None:
    if topic not in topics:
        raise UsageError(f"no topic {topic!r} in {rec.path}; topics: {_listing(topics)}")
    info = topics[topic]
    if info.kind not in kinds:
        raise UsageError(f"topic {topic} is {info.type or 'untyped'}, not {what}")
    if info.count == 0:
        raise InputError(f"topic {topic} has no messages", path=rec.path)


def _joint_topics(topics: Mapping[str, TopicInfo], state: str | None, command: str | None,
                  rec: Recording, auto_command: bool) -> tuple[str, str | None]:
    for t, what in ((state, "`state`"), (command, "`command`")):
        if t:
            _check_topic(topics, t, (JOINT_STATE,), "sensor_msgs/JointState", rec)
    cands = [t.name for t in topics.values() if t.kind == JOINT_STATE and t.count > 0]
    is_cmd = lambda name: "command" in name.lower()  # noqa: E731
    if state is None:
        rest = [c for c in cands if c != command]
        if len(rest) == 1:
            state = rest[0]
        elif command is None and auto_command and len(rest) == 2 and sum(map(is_cmd, rest)) == 1:
            state = next(c for c in rest if not is_cmd(c))
            command = next(c for c in rest if is_cmd(c))
        elif not rest:
            raise InputError(f"no joint state topic (sensor_msgs/JointState) with messages; "
                             f"topics: {_listing(topics)}", path=rec.path)
        else:
            raise UsageError(f"several joint state topics in {rec.path}: {', '.join(rest)}; "
                             f"choose one with `state` TOPIC (and `command` TOPIC)")
    elif command is None and auto_command:
        others = [c for c in cands if c != state]
        if len(others) == 1 and is_cmd(others[0]):
            command = others[0]
    return state, command


def select_topics(rec: Recording, *, cameras: Mapping[str, str | None] | None = None,
                  depth: Mapping[str, str] | None = None, no_depth: bool = False,
                  state: str | None = None, command: str | None = None,
                  auto_command: bool = True) -> Selection:
    """Resolve the streams of a recording (see module doc)."""
    topics = rec.topics()
    if not topics and rec.truncation is not None:  # (salvage) nothing before the damage
        raise InputError(f"not a readable recording: no topic could be read ({rec.truncation.describe()})",
                         path=rec.path)
    image_topics = [t.name for t in topics.values() if t.kind in IMAGE_KINDS and t.count > 0]
    for t in (cameras or {}):
        _check_topic(topics, t, IMAGE_KINDS, f"an image ({IMAGE_TYPES})", rec)
    for t in (depth or {}):
        _check_topic(topics, t, IMAGE_KINDS, f"an image ({IMAGE_TYPES})", rec)
    explicit = set(cameras or {}) | set(depth or {})
    auto = not cameras or not (depth or no_depth)  # auto-detection needs to know which are depth
    probes = probe_images(rec, sorted(explicit | (set(image_topics) if auto else set())))
    if cameras:
        chosen = list(cameras)
        for t in chosen:
            if probes[t].depth:
                raise UsageError(f"topic {t} carries depth ({probes[t].encoding}); attach it to a "
                                 f"camera with `depth` {t}=CAMERA")
    else:
        chosen = sorted(t for t in image_topics if not probes[t].depth)
        if not chosen:
            raise InputError(f"no camera images ({IMAGE_TYPES}) with messages; topics: {_listing(topics)}",
                             path=rec.path)
        same = [(a, b) for a in chosen for b in chosen if b.startswith(a + "/")]
        if same:
            a, b = same[0]
            raise UsageError(f"{a} and {b} look like the same camera in two transports; choose with "
                             f"`camera` TOPIC[=NAME] (candidates: {', '.join(chosen)})")
    defaults = camera_names(chosen)
    names = [(cameras or {}).get(t) or d for t, d in zip(chosen, defaults)]
    if len(set(names)) != len(names):
        raise UsageError(f"camera names must be unique, got {', '.join(names)}")
    cams = [Camera(_safe(n), t) for n, t in zip(names, chosen)]
    by_name = {c.name: c for c in cams}
    if depth:
        for t, cam in depth.items():
            if cam not in by_name:
                raise UsageError(f"`depth` {t}={cam}: no camera {cam!r}; cameras: {', '.join(by_name)}")
            if not probes[t].depth:
                raise UsageError(f"topic {t} is colour ({probes[t].encoding}), not depth (16UC1/32FC1)")
            by_name[cam].depth_topic = t
    elif not no_depth:
        depth_topics = [t for t in image_topics if probes[t].depth]
        for cam in cams:
            cands = [t for t in depth_topics if first_component(t) == first_component(cam.topic)]
            if len(cands) > 1:
                raise UsageError(f"camera {cam.name} has several depth topics: {', '.join(cands)}; choose "
                                 f"with `depth` TOPIC={cam.name} or pass `no_depth`")
            cam.depth_topic = cands[0] if cands else None
    state, command = _joint_topics(topics, state, command, rec, auto_command)
    return Selection(cams, state, command, probes)
