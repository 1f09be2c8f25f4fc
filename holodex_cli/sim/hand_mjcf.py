"""MJCF for a right Allegro hand (v4) built from simple geoms.

Kinematics (link offsets, joint axes and limits) follow Wonik's published right-hand URDF
(``allegro_hand_description_right.urdf``; the same numbers are in MuJoCo Menagerie's
``wonik_allegro``); the links are the URDF's collision boxes, the fingertips spheres. Joint
names use the Allegro ROS driver's ``joint_0.0`` .. ``joint_15.0``: 0-3 index, 4-7 middle,
8-11 ring, 12-15 thumb. Each joint has a position actuator (a PD loop evaluated every physics
step) with the joint's range as its control range. Hand geoms collide with the world but not
with each other (no finger-finger contact), and the hand is gravity-compensated, as the Allegro
driver's controller does.

Hand frame: +z along the fingers, +x the palm normal (fingers curl towards +x), +y towards the
index finger.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

JOINT_NAMES = [f"joint_{i}.0" for i in range(16)]
FINGERS = ("index", "middle", "ring", "thumb")
FINGER_JOINTS = {f: list(range(4 * i, 4 * i + 4)) for i, f in enumerate(FINGERS)}

_FINGER_LIMITS = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
_THUMB_LIMITS = [(0.263, 1.396), (-0.105, 2.0), (-0.189, 1.644), (-0.162, 1.719)]
JOINT_LIMITS = np.array(_FINGER_LIMITS * 3 + _THUMB_LIMITS, dtype=np.float64)  # (16, 2) rad

TIP_RADIUS = 0.012
LINK_RGBA = "0.16 0.16 0.17 1"
TIP_RGBA = "0.92 0.92 0.9 1"


@dataclass(frozen=True)
class HandGains:
    """PD gains of the position actuators and joint properties (SI units)."""

    kp: float = 3.0  # N m / rad
    damping: float = 0.12  # N m s / rad, joint damping (the D term)
    armature: float = 0.002  # reflected motor inertia, kg m^2
    frictionloss: float = 0.005


def _box(name: str, half: tuple[float, float, float], pos: tuple[float, float, float],
         rgba: str = LINK_RGBA) -> str:
    h = " ".join(f"{v:.5g}" for v in half)
    p = " ".join(f"{v:.5g}" for v in pos)
    return f'<geom name="{name}" class="hand" type="box" size="{h}" pos="{p}" rgba="{rgba}"/>'


def _tip(name: str, z: float) -> str:
    return (f'<geom name="{name}_tip" class="hand" type="sphere" size="{TIP_RADIUS}" '
            f'pos="0 0 {z:.5g}" rgba="{TIP_RGBA}" friction="1.2 0.01 0.001"/>'
            f'<site name="{name}_tip" pos="0 0 {z:.5g}" size="0.004" group="4"/>')


def _finger(name: str, first_joint: int, pos: str, quat: str | None) -> str:
    j = [f"joint_{first_joint + k}.0" for k in range(4)]
    lim = _FINGER_LIMITS
    q = f' quat="{quat}"' if quat else ""
    return (
        f'<body name="{name}_base" pos="{pos}"{q}>'
        f'<joint name="{j[0]}" axis="0 0 1" range="{lim[0][0]} {lim[0][1]}"/>'
        + _box(f"{name}_base", (0.0098, 0.01375, 0.0082), (0, 0, 0.0082))
        + f'<body name="{name}_proximal" pos="0 0 0.0164">'
        f'<joint name="{j[1]}" range="{lim[1][0]} {lim[1][1]}"/>'
        + _box(f"{name}_proximal", (0.0098, 0.01375, 0.027), (0, 0, 0.027))
        + f'<body name="{name}_medial" pos="0 0 0.054">'
        f'<joint name="{j[2]}" range="{lim[2][0]} {lim[2][1]}"/>'
        + _box(f"{name}_medial", (0.0098, 0.01375, 0.0192), (0, 0, 0.0192))
        + f'<body name="{name}_distal" pos="0 0 0.0384">'
        f'<joint name="{j[3]}" range="{lim[3][0]} {lim[3][1]}"/>'
        + _box(f"{name}_distal", (0.0098, 0.01375, 0.0100), (0, 0, 0.0100))
        + _tip(name, 0.0267)
        + "</body></body></body></body>")


def _thumb() -> str:
    lim = _THUMB_LIMITS
    return (
        '<body name="thumb_base" pos="-0.0182 0.019333 -0.045987" '
        'quat="0.477714 -0.521334 -0.521334 -0.477714">'
        f'<joint name="joint_12.0" axis="-1 0 0" range="{lim[0][0]} {lim[0][1]}"/>'
        + _box("thumb_base", (0.0179, 0.017, 0.02275), (-0.0179, 0.009, 0.0145))
        + '<body name="thumb_proximal" pos="-0.027 0.005 0.0399">'
        f'<joint name="joint_13.0" axis="0 0 1" range="{lim[1][0]} {lim[1][1]}"/>'
        + _box("thumb_proximal", (0.0098, 0.01375, 0.00885), (0, 0, 0.00885))
        + '<body name="thumb_medial" pos="0 0 0.0177">'
        f'<joint name="joint_14.0" range="{lim[2][0]} {lim[2][1]}"/>'
        + _box("thumb_medial", (0.0098, 0.01375, 0.0257), (0, 0, 0.0257))
        + '<body name="thumb_distal" pos="0 0 0.0514">'
        f'<joint name="joint_15.0" range="{lim[3][0]} {lim[3][1]}"/>'
        + _box("thumb_distal", (0.0098, 0.01375, 0.0157), (0, 0, 0.0157))
        + _tip("thumb", 0.0423)
        + "</body></body></body></body>")


def hand_defaults(gains: HandGains = HandGains()) -> str:
    """The ``<default>`` classes the hand's elements use."""
    return (
        '<default class="hand">'
        f'<joint type="hinge" axis="0 1 0" damping="{gains.damping}" armature="{gains.armature}" '
        f'frictionloss="{gains.frictionloss}" limited="true" solreflimit="0.004 1"/>'
        '<geom contype="1" conaffinity="0" density="1000" friction="0.9 0.01 0.001" condim="3"/>'
        f'<position kp="{gains.kp}" ctrllimited="true"/>'
        '</default>')


def hand_body(pos: str, xyaxes: str) -> str:
    """The hand's ``<body>`` (fixed to the world: no free joint, the wrist does not move)."""
    xml = (
        f'<body name="palm" childclass="hand" pos="{pos}" xyaxes="{xyaxes}">'
        + _box("palm", (0.0204, 0.0565, 0.0475), (-0.0093, 0, -0.0475))
        + '<geom name="wrist_mount" type="cylinder" size="0.03 0.04" pos="-0.0093 0 -0.135" '
          'contype="0" conaffinity="0" rgba="0.55 0.56 0.6 1"/>'
        + _finger("index", 0, "0 0.0435 -0.001542", "0.999048 -0.0436194 0 0")
        + _finger("middle", 4, "0 0 0.0007", None)
        + _finger("ring", 8, "0 -0.0435 -0.001542", "0.999048 0.0436194 0 0")
        + _thumb()
        + "</body>")
    return xml.replace("<body ", '<body gravcomp="1" ')


def hand_actuators() -> str:
    rows = []
    for name, (lo, hi) in zip(JOINT_NAMES, JOINT_LIMITS):
        rows.append(f'<position class="hand" name="act_{name}" joint="{name}" '
                    f'ctrlrange="{lo} {hi}"/>')
    return "<actuator>" + "".join(rows) + "</actuator>"


def hand_contact_excludes() -> str:
    pairs = [("palm", f"{f}_base") for f in FINGERS] + [("palm", "thumb_proximal")]
    return "<contact>" + "".join(f'<exclude body1="{a}" body2="{b}"/>' for a, b in pairs) + "</contact>"
