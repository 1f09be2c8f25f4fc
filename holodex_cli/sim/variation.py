"""Scenes that vary as a real lab's do (``--scene varied``), drawn per episode from its seed.

``clean`` is the rig as it always rendered: the same lights, fixed cameras, an empty table, no
sensor noise (``scene_xml`` gets no variation and writes the same document, byte for byte).
``varied`` draws, for each episode:

- lights: the key light's direction (azimuth, elevation), intensity and colour, an optional fill
  light, the headlight's ambient and diffuse levels;
- textures: the table's (builtin ``checker`` or ``gradient``, two colours, tile count) and each
  backdrop wall's (``gradient``, ``checker`` or flat colour);
- cameras: each camera moved by up to ``CAMERA_SHIFT_M`` per axis, turned by up to
  ``CAMERA_TURN_DEG`` about each of its own axes and its vertical field of view changed by up to
  ``FOVY_DEG``;
- one to three distractors: static boxes, cylinders and spheres on the table, outside the hand's
  and the object's workspace (``keep_out``), in view of at least one camera, never between a
  camera and the workspace, with no collisions (``contype=0``: the physics is the clean scene's);
- the sensor: a colour gain per channel (white balance), Gaussian noise, and a JPEG quality, the
  compression a recorder writing ``sensor_msgs/CompressedImage`` applies.

Record and eval draw from disjoint seed streams (``SeedSequence([seed, episode, purpose])``
with one purpose key each, and clean's streams are ``[seed, episode]``), so a policy never meets
its test scenes among its demos even when both use the same ``--seed``. Colours come from hue
ranges by object split: training objects' episodes take table, wall, distractor and light hues
from ``SEEN_HUES``, unseen objects' from ``UNSEEN_HUES``, so the unseen column is scored on
textures and light colours none of the demos had.
"""

from __future__ import annotations

import colorsys
import json
import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from holodex_cli.errors import UsageError

SCENES = ("clean", "varied")
PURPOSE_KEYS = {"record": 0x5EC0, "eval": 0xE7A1}  # disjoint streams from clean's [seed, episode]
# hue ranges (of the HSV circle, 0..1) of training objects' episodes and of unseen objects':
# apart by 0.04 at both ends, so no colour (nor a rounded one) is in both
SEEN_HUES = (0.02, 0.48)
UNSEEN_HUES = (0.52, 0.98)
CAMERA_SHIFT_M = 0.015  # per axis
CAMERA_TURN_DEG = 3.0  # about each camera axis (so at most ~5.2 degrees in all)
FOVY_DEG = 3.0
JPEG_QUALITY = (55, 90)
NOISE_STD = (1.5, 5.0)  # of 255
GAIN = 0.06  # per-channel gain within 1 +- GAIN
TABLE_X = (-0.33, 0.33)  # where a distractor may stand (the table top, less a rim)
TABLE_Y = (-0.25, 0.41)
KEEP_OUT = (0.10, 0.13, 0.22)  # half-width in x, reach behind and ahead of the hand in y (m)
CLEARANCE_M = 0.02


def check_scene(scene: str) -> str:
    if scene not in SCENES:
        raise UsageError(f"`scene` must be one of {', '.join(SCENES)}, got {scene!r}")
    return scene


@dataclass(frozen=True)
class Light:
    pos: tuple[float, float, float]
    dir: tuple[float, float, float]
    diffuse: tuple[float, float, float]
    specular: tuple[float, float, float]


@dataclass(frozen=True)
class Texture:
    builtin: str  # checker | gradient | flat
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    repeat: tuple[float, float]


@dataclass(frozen=True)
class Camera:
    name: str
    pos: tuple[float, float, float]
    xyaxes: tuple[float, ...]  # the camera's x (right) and y (up) axes in the world
    fovy: float
    shift_m: tuple[float, float, float]  # from the clean pose
    turn_deg: tuple[float, float, float]  # about the clean camera's right, up and back axes
    fovy_change_deg: float


@dataclass(frozen=True)
class Distractor:
    name: str
    type: str  # box | cylinder | sphere
    size: tuple[float, ...]  # MJCF half-sizes
    pos: tuple[float, float, float]
    yaw: float
    rgba: tuple[float, float, float, float]

    @property
    def radius(self) -> float:
        """The radius of the vertical cylinder around its axis that holds it."""
        if self.type == "box":
            return math.hypot(self.size[0], self.size[1])
        return self.size[0]

    @property
    def height(self) -> float:
        return 2 * (self.size[0] if self.type == "sphere" else self.size[-1])


@dataclass(frozen=True)
class SceneVariation:
    purpose: str  # record | eval
    unseen: bool  # drawn from the unseen objects' hues
    headlight_ambient: float
    headlight_diffuse: float
    lights: tuple[Light, ...]
    table: Texture
    walls: tuple[Texture, ...]  # back, left, right, front
    cameras: tuple[Camera, ...]
    distractors: tuple[Distractor, ...]
    gain: tuple[float, float, float]
    noise_std: float
    jpeg_quality: int
    noise_seed: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def camera(self, name: str) -> Camera:
        return next(c for c in self.cameras if c.name == name)

    def sensor(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The camera's own degradation: colour gain and Gaussian noise (uint8 in and out)."""
        out = rgb.astype(np.float32) * np.asarray(self.gain, np.float32)
        out += rng.normal(0.0, self.noise_std, size=rgb.shape).astype(np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def compress(self, rgb: np.ndarray) -> np.ndarray:
        """A JPEG round trip at the drawn quality: what a policy reading a recorder's
        ``CompressedImage`` topic gets."""
        return jpeg_round_trip(rgb, self.jpeg_quality)


def jpeg_round_trip(rgb: np.ndarray, quality: int) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def variation_rng(seed: int, episode: int, purpose: str) -> np.random.Generator:
    if purpose not in PURPOSE_KEYS:
        raise ValueError(f"unknown purpose {purpose!r}")
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(episode),
                                                         PURPOSE_KEYS[purpose]]))


def _colour(rng, hues, sat, val) -> tuple[float, float, float]:
    h = rng.uniform(*hues)
    return tuple(round(float(c), 4) for c in colorsys.hsv_to_rgb(h, rng.uniform(*sat),
                                                                  rng.uniform(*val)))


def _texture(rng, hues, kinds, repeat) -> Texture:
    kind = str(rng.choice(kinds))
    rgb1 = _colour(rng, hues, (0.08, 0.45), (0.35, 0.85))
    rgb2 = _colour(rng, hues, (0.08, 0.45), (0.35, 0.85))
    n = float(rng.integers(*repeat))
    return Texture(kind, rgb1, rgb1 if kind == "flat" else rgb2, (n, n))


def _light(rng, hues, target, level) -> Light:
    azimuth = rng.uniform(0, 2 * math.pi)
    elevation = math.radians(rng.uniform(40, 80))
    toward = np.array([math.cos(azimuth) * math.cos(elevation),
                       math.sin(azimuth) * math.cos(elevation), math.sin(elevation)])
    pos = np.asarray(target) + 0.95 * toward
    tint = colorsys.hsv_to_rgb(rng.uniform(*hues), rng.uniform(0.08, 0.3), 1.0)
    intensity = rng.uniform(*level)
    diffuse = tuple(round(float(intensity * c), 4) for c in tint)
    spec = round(float(rng.uniform(0.0, 0.2)), 4)
    return Light(tuple(round(float(v), 4) for v in pos), tuple(round(float(-v), 5) for v in toward),
                 diffuse, (spec, spec, spec))


def look_axes(pos, target) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, forward) of a camera at ``pos`` looking at ``target`` with z up in the image."""
    fwd = np.asarray(target, float) - np.asarray(pos, float)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return right, np.cross(right, fwd), fwd


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _camera(rng, pose) -> Camera:
    right, up, fwd = look_axes(pose.pos, pose.target)
    shift = rng.uniform(-CAMERA_SHIFT_M, CAMERA_SHIFT_M, size=3)
    turn = rng.uniform(-CAMERA_TURN_DEG, CAMERA_TURN_DEG, size=3)
    rot = np.eye(3)
    for axis, deg in zip((right, up, -fwd), turn):
        rot = _rotation(axis, math.radians(deg)) @ rot
    dfovy = rng.uniform(-FOVY_DEG, FOVY_DEG)
    axes = np.concatenate([rot @ right, rot @ up])
    return Camera(pose.name, tuple(round(float(v), 5) for v in np.asarray(pose.pos) + shift),
                  tuple(round(float(v), 6) for v in axes), round(float(pose.fovy + dfovy), 4),
                  tuple(round(float(v), 5) for v in shift), tuple(round(float(v), 4) for v in turn),
                  round(float(dfovy), 4))


def keep_out(rig) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1): the table area under the hand's reach and the task's object."""
    hx, hy = rig.hand_pos[0], rig.hand_pos[1]
    half, back, ahead = KEEP_OUT
    return hx - half, hx + half, hy - back, hy + ahead


def _segment_distance(p, a, b) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _in_view(point, cam: Camera, margin: float = 0.8) -> bool:
    x, y = np.asarray(cam.xyaxes[:3]), np.asarray(cam.xyaxes[3:])
    back = np.cross(x, y)
    v = np.asarray(point) - np.asarray(cam.pos)
    depth = -float(np.dot(v, back))
    if depth <= 0.02:
        return False
    half = math.tan(math.radians(cam.fovy) / 2) * margin
    return abs(np.dot(v, x)) / depth < half and abs(np.dot(v, y)) / depth < half


def _distractor(rng, i, hues, rig, cameras) -> Distractor | None:
    x0, x1, y0, y1 = keep_out(rig)
    kind = str(rng.choice(["box", "cylinder", "sphere"]))
    if kind == "box":
        size = tuple(round(float(v), 4) for v in (*rng.uniform(0.012, 0.03, 2),
                                                  rng.uniform(0.01, 0.03)))
    elif kind == "cylinder":
        size = (round(float(rng.uniform(0.012, 0.028)), 4),
                round(float(rng.uniform(0.012, 0.03)), 4))
    else:
        size = (round(float(rng.uniform(0.012, 0.025)), 4),)
    rgba = (*_colour(rng, hues, (0.3, 0.9), (0.3, 0.95)), 1.0)
    yaw = round(float(rng.uniform(0, math.pi)), 4)
    probe = Distractor(f"distractor_{i}", kind, size, (0.0, 0.0, 0.0), yaw, rgba)
    r, h = probe.radius, probe.height
    for _ in range(200):
        x = rng.uniform(TABLE_X[0] + r, TABLE_X[1] - r)
        y = rng.uniform(TABLE_Y[0] + r, TABLE_Y[1] - r)
        if x0 - r - CLEARANCE_M < x < x1 + r + CLEARANCE_M and \
                y0 - r - CLEARANCE_M < y < y1 + r + CLEARANCE_M:
            continue  # in the hand's or the object's way
        centre = np.array([x, y, h / 2])
        if not any(_in_view(centre, c) for c in cameras):
            continue
        # never between a camera and what it looks at (the clean view's target)
        if any(_segment_distance(centre, np.asarray(c.pos), np.asarray(p.target))
               < r + h / 2 + 0.015 for c, p in zip(cameras, rig.camera_poses)):
            continue
        return Distractor(probe.name, kind, size, (round(float(x), 4), round(float(y), 4),
                                                   round(h / 2, 4)), yaw, rgba)
    return None


def draw_variation(rig, seed: int, episode: int, purpose: str, unseen: bool) -> SceneVariation:
    """The varied scene of episode ``episode`` of a ``purpose`` (record | eval) run on ``rig``."""
    rng = variation_rng(seed, episode, purpose)
    hues = UNSEEN_HUES if unseen else SEEN_HUES
    target = np.asarray(rig.camera_poses[0].target, float)
    lights = [_light(rng, hues, target, (0.3, 0.75))]
    if rng.random() < 0.5:
        lights.append(_light(rng, hues, target, (0.1, 0.35)))
    table = _texture(rng, hues, ["checker", "gradient"], (3, 10))
    walls = tuple(_texture(rng, hues, ["gradient", "checker", "flat"], (1, 5)) for _ in range(4))
    cameras = tuple(_camera(rng, pose) for pose in rig.camera_poses)
    distractors: list[Distractor] = []
    wanted = int(rng.integers(1, 4))
    for _ in range(12):
        if len(distractors) == wanted:
            break
        d = _distractor(rng, len(distractors), hues, rig, cameras)
        if d is not None and all(math.hypot(d.pos[0] - o.pos[0], d.pos[1] - o.pos[1])
                                 > d.radius + o.radius + 0.01 for o in distractors):
            distractors.append(d)
    if not distractors:
        raise RuntimeError(f"no place for a distractor in the {rig.name} rig's view")
    return SceneVariation(
        purpose=purpose, unseen=bool(unseen),
        headlight_ambient=round(float(rng.uniform(0.2, 0.45)), 4),
        headlight_diffuse=round(float(rng.uniform(0.3, 0.65)), 4),
        lights=tuple(lights), table=table, walls=walls, cameras=cameras,
        distractors=tuple(distractors),
        gain=tuple(round(float(g), 4) for g in rng.uniform(1 - GAIN, 1 + GAIN, 3)),
        noise_std=round(float(rng.uniform(*NOISE_STD)), 3),
        jpeg_quality=int(rng.integers(JPEG_QUALITY[0], JPEG_QUALITY[1] + 1)),
        noise_seed=int(rng.integers(2**63)))
