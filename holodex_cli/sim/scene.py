"""The MJCF world: a table, the fixed right Allegro hand above it, three cameras.

Tasks add their own bodies (``task_xml``) and assets, and choose the rig's layout
(``RigLayout``: where the hand is, which way its palm faces, where the cameras look). The
default, ``PALM_DOWN``, has the palm facing the table with the fingers pointing along world
+y; ``PALM_UP`` turns the palm to the sky (fingers still along +y) for in-hand tasks with a
free object on the palm. The wrist is fixed, as the paper's arm was during a task.
World frame: z up, table top at z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

from holodex_cli.sim import hand_mjcf

CAMERAS = ("cam_1", "cam_2", "cam_3")
DEPTH_CAMERAS = ("cam_1",)

PHYSICS_TIMESTEP = 0.002  # s: 500 Hz physics; the position actuators' PD loop runs every step
HAND_POS = (0.0, 0.0, 0.16)
# hand x (palm normal) -> world -z, hand y (towards the index) -> world -x, fingers -> world +y
HAND_XYAXES = "0 0 -1 -1 0 0"


@dataclass(frozen=True)
class CameraPose:
    name: str
    pos: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float


# Three fixed views of the workspace under the fingers (front-left, right side, overhead-back).
CAMERA_POSES = (
    CameraPose("cam_1", (-0.15, 0.29, 0.24), (0.0, 0.055, 0.07), 50.0),
    CameraPose("cam_2", (0.25, 0.12, 0.15), (0.0, 0.055, 0.07), 50.0),
    CameraPose("cam_3", (0.03, 0.31, 0.10), (0.0, 0.05, 0.07), 50.0),
)


@dataclass(frozen=True)
class RigLayout:
    """Where the hand sits and faces, and where the cameras look (one per task)."""

    name: str
    hand_pos: tuple[float, float, float]
    hand_xyaxes: str  # MJCF xyaxes of the palm body (hand x = palm normal, hand z = fingers)
    camera_poses: tuple[CameraPose, ...]

    @property
    def palm_normal(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.hand_xyaxes.split()[:3])


PALM_DOWN = RigLayout("palm-down", HAND_POS, HAND_XYAXES, CAMERA_POSES)

# Palm up: hand x (palm normal) -> world +z, hand y (towards the index) -> world +x, fingers ->
# world +y. The palm's surface is at z = 0.10 + 0.0111, the palm spans y in [-0.095, 0] and
# x in [-0.0565, 0.0565]; the table is 11 cm below, where a dropped object lands.
PALM_UP_HAND_POS = (0.0, 0.0, 0.10)
PALM_UP = RigLayout(
    "palm-up", PALM_UP_HAND_POS, "0 0 1 1 0 0",
    (  # above the palm: front-left over the fingers, right side, overhead from the wrist
        CameraPose("cam_1", (-0.13, 0.11, 0.29), (0.0, -0.035, 0.12), 40.0),
        CameraPose("cam_2", (0.20, -0.06, 0.26), (0.0, -0.035, 0.12), 40.0),
        CameraPose("cam_3", (0.02, -0.11, 0.33), (0.0, -0.03, 0.12), 46.0),
    ))


def _camera_xml(cam: CameraPose) -> str:
    """A fixed camera looking from ``pos`` at ``target`` (z up in the image)."""
    import numpy as np

    pos = np.array(cam.pos, float)
    fwd = np.array(cam.target, float) - pos
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    vals = " ".join(f"{v:.5f}" for v in (*right, *up))
    p = " ".join(f"{v:.4f}" for v in pos)
    return f'<camera name="{cam.name}" mode="fixed" pos="{p}" xyaxes="{vals}" fovy="{cam.fovy}"/>'


_CLEAN_HEADLIGHT = ('<headlight ambient="0.35 0.35 0.35" diffuse="0.55 0.55 0.55" '
                    'specular="0.1 0.1 0.1"/>')
_CLEAN_TABLE_TEX = ('<texture name="table_tex" type="2d" builtin="checker" rgb1="0.62 0.55 0.45"\n'
                    '             rgb2="0.58 0.51 0.42" width="64" height="64"/>\n'
                    '    <material name="table_mat" texture="table_tex" texrepeat="6 6"/>')
_CLEAN_LIGHTS = ('<light name="key" pos="0.3 -0.3 0.9" dir="-0.3 0.3 -0.9" castshadow="false"\n'
                 '           diffuse="0.5 0.5 0.5"/>')
_WALLS = (  # name, half-sizes, position, clean colour
    ("wall_back", "0.6 0.01 0.5", "0 -0.35 0.4", "0.62 0.66 0.7 1"),
    ("wall_left", "0.01 0.6 0.5", "-0.45 0.1 0.4", "0.7 0.7 0.72 1"),
    ("wall_right", "0.01 0.6 0.5", "0.45 0.1 0.4", "0.68 0.7 0.74 1"),
    ("wall_front", "0.6 0.01 0.5", "0 0.6 0.4", "0.6 0.64 0.68 1"),
)
_CLEAN_WALLS = "\n    ".join(
    f'<geom name="{n}" type="box" size="{size}" pos="{pos}" contype="0"\n'
    f'          conaffinity="0" rgba="{rgba}"/>' for n, size, pos, rgba in _WALLS)


def _vec(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _varied_parts(variation, rig: RigLayout) -> tuple[str, str, str, str, str, str]:
    """(headlight, assets, lights, walls, cameras, distractors) of a ``SceneVariation``."""
    v = variation
    headlight = (f'<headlight ambient="{_vec([v.headlight_ambient] * 3)}" '
                 f'diffuse="{_vec([v.headlight_diffuse] * 3)}" specular="0.1 0.1 0.1"/>')
    textures = [("table", v.table, 64)] + [(n, t, 32) for (n, *_), t in zip(_WALLS, v.walls)]
    assets = "\n    ".join(
        f'<texture name="{n}_tex" type="2d" builtin="{t.builtin}" rgb1="{_vec(t.rgb1)}" '
        f'rgb2="{_vec(t.rgb2)}" width="{px}" height="{px}"/>'
        f'<material name="{n}_mat" texture="{n}_tex" texrepeat="{_vec(t.repeat)}"/>'
        for n, t, px in textures)
    lights = "\n    ".join(
        f'<light name="{"key" if i == 0 else f"fill_{i}"}" pos="{_vec(li.pos)}" '
        f'dir="{_vec(li.dir)}" castshadow="false" diffuse="{_vec(li.diffuse)}" '
        f'specular="{_vec(li.specular)}"/>'
        for i, li in enumerate(v.lights))
    walls = "\n    ".join(
        f'<geom name="{n}" type="box" size="{size}" pos="{pos}" contype="0" conaffinity="0" '
        f'material="{n}_mat"/>' for n, size, pos, _ in _WALLS)
    cameras = "".join(
        f'<camera name="{c.name}" mode="fixed" pos="{_vec(c.pos)}" xyaxes="{_vec(c.xyaxes)}" '
        f'fovy="{c.fovy:.6g}"/>' for c in v.cameras)
    extras = "".join(
        f'<geom name="{d.name}" type="{d.type}" size="{_vec(d.size)}" pos="{_vec(d.pos)}" '
        f'euler="0 0 {d.yaw:.6g}" rgba="{_vec(d.rgba)}" contype="0" conaffinity="0" group="0"/>'
        for d in v.distractors)
    return headlight, assets, lights, walls, cameras, extras


def scene_xml(task_xml: str = "", task_assets: str = "", *, max_image_size: int = 256,
              gains: hand_mjcf.HandGains = hand_mjcf.HandGains(),
              rig: RigLayout = PALM_DOWN, variation=None) -> str:
    """The full MJCF document; ``max_image_size`` sizes the offscreen framebuffer.

    ``variation`` (a ``sim.variation.SceneVariation``) replaces the lights, the table's and
    walls' textures and the cameras and adds its distractors; None is the clean scene."""
    size = max(64, int(max_image_size))
    hand_pos = " ".join(str(v) for v in rig.hand_pos)
    if variation is None:
        headlight, table_assets = _CLEAN_HEADLIGHT, _CLEAN_TABLE_TEX
        lights, walls = _CLEAN_LIGHTS, _CLEAN_WALLS
        cameras, extras = "".join(_camera_xml(c) for c in rig.camera_poses), ""
    else:
        headlight, table_assets, lights, walls, cameras, extras = _varied_parts(variation, rig)
    return f"""<mujoco model="holodex_allegro_rig">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{PHYSICS_TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <visual>
    <global offwidth="{size}" offheight="{size}"/>
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="8"/>
    {headlight}
    <map znear="0.01" zfar="20"/>
  </visual>
  <default>
    {hand_mjcf.hand_defaults(gains)}
    <default class="world">
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.01 0.001"/>
    </default>
  </default>
  <asset>
    {table_assets}
    {task_assets}
  </asset>
  <worldbody>
    {lights}
    <geom name="table" class="world" type="box" size="0.35 0.35 0.01" pos="0 0.08 -0.01"
          material="table_mat"/>
    <!-- backdrop walls (a skybox costs more to render than the whole rig) -->
    {walls}
    {cameras}
    {hand_mjcf.hand_body(hand_pos, rig.hand_xyaxes)}
    {task_xml}{extras}
  </worldbody>
  {hand_mjcf.hand_contact_excludes()}
  {hand_mjcf.hand_actuators()}
</mujoco>
"""
