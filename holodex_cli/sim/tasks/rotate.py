"""In-hand task (the paper's planar rotation): turn a free object on the upturned palm to a goal.

The hand lies palm up (``scene.PALM_UP``), the wrist fixed. A free object (a bar, a can, a
cross, a block, a tee; each with a pale mark on top so that its yaw shows in the images)
rests on the palm at a random position (a 3.6 x 2 cm patch of the palm's front half), its mark
turned 60-120 degrees clockwise of the goal direction (+y, towards the fingers). Success: the
mark points within 20 degrees of the goal direction, the object still in the hand (at palm
height and upright), and it stays so for 2 s, within 30 s. An object that falls off the hand is
a failure (``failed``), and the teacher stops. The teacher (``rotate_teacher``) twists the
object between two fingertips, sizes its last stroke to end at the goal, lets go and waits.

Why the goal is an orientation and not "90 degrees from wherever it started": from one image a
memoryless policy cannot tell how far the object has turned since a start it never saw, and a
demo's last frames (object at rest, hand open) look like another demo's first. Traced on the
development seeds, VINN re-picked those end frames and stalled short of the turn. With a goal
the cameras show, a finished object never looks like one that is about to start.

Why it must be held there (this release; until then, turning as far as the goal was enough):
a policy that cannot see the object, and so never knows when it is done, could succeed by
turning for ever. On the report seeds (demos 777, eval 9000, training objects; README
"Results") the joint-state nearest neighbour with the image policy's rule turned the object far
enough in 30 of 50 episodes. Turning through the goal's 40-degree window takes well under the
2 s hold (a whole 34-46 degree stroke's arc takes about 1 s at speed 1), and between two strokes
the object rests for about 1.65 s (the release, lift, hover and approach waypoints at speed 1).
The hold is timed between calls of ``success``: the scoring loop and the recorder ask every 20 ms.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from holodex_cli.sim import gl
from holodex_cli.sim.objects import ObjectSpec
from holodex_cli.sim.scene import PALM_UP
from holodex_cli.sim.tasks.base import EpisodeSetup, Task
from holodex_cli.sim.teacher import TaskTeacher, TeacherParams

mujoco = gl.import_mujoco()

PALM_TOP = PALM_UP.hand_pos[2] + 0.0111  # z of the palm's surface (palm box top in hand x)
PALM_X = (-0.0565, 0.0565)  # the palm's extent in world x and y
PALM_Y = (-0.095, 0.0)
DROP_MARGIN = 0.012  # an object whose centre sinks this far below its resting height fell off
MAX_TILT_RAD = math.radians(25)  # "planar": the object must stay upright to count
GOAL_TOL_RAD = math.radians(20)  # the mark within this of the goal direction counts as there
HOLD_S = 2.0  # ... and it must stay there, in hand, this long: longer than a stroke's pause
START_X = (-0.018, 0.018)  # object centre at the start (world, m): the front half of the palm,
START_Y = (-0.048, -0.028)  # behind the curled fingers' knuckles, where the fingertips reach
OBJECT_DENSITY = 600.0
MARK_RGBA = "0.97 0.97 0.95 1"


def _obj(name, shape, size, rgba, split):
    return ObjectSpec(name=name, shape=shape, size=size, rgba=rgba, split=split)


# size: box (half x, half y, half z); disc (radius, half height); cross (arm half-length,
# arm half-width, half height); tee (bar half-length, half-width, half height): a bar along x
# with a stem of the same width along -y from the centre.
CATALOGUE = (
    _obj("red-bar", "box", (0.031, 0.018, 0.016), (0.85, 0.15, 0.12, 1), "train"),
    _obj("blue-can", "disc", (0.024, 0.017), (0.15, 0.3, 0.85, 1), "train"),
    _obj("green-cross", "cross", (0.028, 0.010, 0.016), (0.2, 0.7, 0.25, 1), "train"),
    _obj("yellow-block", "box", (0.022, 0.019, 0.018), (0.92, 0.85, 0.15, 1), "unseen"),
    _obj("purple-can", "disc", (0.021, 0.018), (0.55, 0.2, 0.7, 1), "unseen"),
    _obj("orange-tee", "tee", (0.028, 0.011, 0.017), (0.95, 0.55, 0.1, 1), "unseen"),
)


def half_height(obj: ObjectSpec) -> float:
    return obj.size[1] if obj.shape == "disc" else obj.size[2]


def footprint(obj: ObjectSpec) -> list[tuple[str, tuple[float, ...], tuple[float, float]]]:
    """The object's parts in its own frame: (kind, 2-D half sizes or radius, centre xy)."""
    s = obj.size
    if obj.shape == "box":
        return [("box", (s[0], s[1]), (0.0, 0.0))]
    if obj.shape == "disc":
        return [("disc", (s[0],), (0.0, 0.0))]
    if obj.shape == "cross":
        return [("box", (s[0], s[1]), (0.0, 0.0)), ("box", (s[1], s[0]), (0.0, 0.0))]
    if obj.shape == "tee":
        stem = s[0] * 0.8
        return [("box", (s[0], s[1]), (0.0, 0.0)), ("box", (s[1], stem / 2), (0.0, -stem / 2))]
    raise ValueError(f"unknown rotate shape {obj.shape!r}")


def ray_hit(obj: ObjectSpec, theta: float) -> tuple[float, float, float]:
    """Where a ray from the object's centre at object-frame angle ``theta`` leaves its outline:
    (distance, angle between the ray and the outline's outward normal there, normal angle)."""
    u = np.array([math.cos(theta), math.sin(theta)])
    best, off, normal = 0.0, 0.0, theta
    for kind, half, centre in footprint(obj):
        if kind == "disc":
            if half[0] > best:
                best, off, normal = half[0], 0.0, theta
            continue
        c = np.array(centre)
        lo, hi = c - np.array(half), c + np.array(half)
        if np.any(lo > 1e-9) or np.any(hi < -1e-9):
            continue  # parts that do not contain the centre are reached through another part
        t, axis = math.inf, 0
        for k in range(2):
            if abs(u[k]) > 1e-9:
                tk = (hi[k] if u[k] > 0 else lo[k]) / u[k]
                if tk < t:
                    t, axis = tk, k
        if t > best:
            best, off = t, math.acos(min(1.0, abs(float(u[axis]))))
            normal = (0.0 if u[0] > 0 else math.pi) if axis == 0 else math.copysign(math.pi / 2, u[1])
    return best, off, normal


def ray_extent(obj: ObjectSpec, theta: float) -> float:
    """Distance from the object's centre to its outline along object-frame angle ``theta``."""
    return ray_hit(obj, theta)[0]


def pinch_angles(obj: ObjectSpec, max_off_deg: float = 32.0) -> list[float]:
    """Object-frame angles where two fingertips may press from opposite sides (a pinch): the
    ray meets the outline within ``max_off_deg`` of its normal on both sides."""
    out = []
    for a in range(0, 360, 5):
        th = math.radians(a)
        if all(ray_hit(obj, t)[1] <= math.radians(max_off_deg) for t in (th, th + math.pi)):
            out.append(th)
    return out


Contact = tuple[np.ndarray, np.ndarray]  # a point on the outline and its outward normal (2-D)
COUPLE_OFFSETS = (0.6, 0.3)  # couple contacts sit this fraction of the way out along their face


def _unit(a: float) -> np.ndarray:
    return np.array([math.cos(a), math.sin(a)])


def couples(obj: ObjectSpec) -> list[tuple[Contact, Contact]]:
    """Contact pairs on opposite faces, offset so that pushing both into the object (along
    their normals) turns it counter-clockwise: a couple, as when twisting a key."""
    out = []
    if obj.shape == "box":
        for k in (0, 1):
            for off in COUPLE_OFFSETS:
                pair = []
                for side in (0, 2):
                    n = _unit((k + side) * math.pi / 2)
                    t = np.array([-n[1], n[0]])  # z x n: the counter-clockwise tangent
                    h_n, h_t = (obj.size[0], obj.size[1]) if k == 0 else (obj.size[1], obj.size[0])
                    pair.append((n * h_n + t * off * h_t, n))
                out.append(tuple(pair))
    elif obj.shape in ("cross", "tee"):
        length, hw = obj.size[0], obj.size[1]
        arms = (0, 1) if obj.shape == "cross" else (0,)
        for k in arms:
            for along in (0.65, 0.85):
                pair = []
                for side in (0, 2):
                    d = _unit((k + side) * math.pi / 2)
                    n = -np.array([-d[1], d[0]])  # the arm's side that a CCW turn pushes into
                    pair.append((d * along * length + n * hw, n))
                out.append(tuple(pair))
    return out


def pinches(obj: ObjectSpec) -> list[tuple[Contact, Contact]]:
    """Contact pairs on a line through the centre (friction does the turning)."""
    out = []
    for th in pinch_angles(obj):
        pair = []
        for t in (th, th + math.pi):
            r, _, normal = ray_hit(obj, t)
            pair.append((_unit(t) * r, _unit(normal)))
        out.append(tuple(pair))
    return out


def _geoms(obj: ObjectSpec) -> str:
    rgba, hz = obj.rgba_text, half_height(obj)
    out = []
    for i, (kind, half, (cx, cy)) in enumerate(footprint(obj)):
        if kind == "disc":
            out.append(f'<geom name="rot_part_{i}" class="world" type="cylinder" '
                       f'size="{half[0]} {hz}" pos="{cx} {cy} 0" rgba="{rgba}" '
                       f'density="{OBJECT_DENSITY}"/>')
        else:
            out.append(f'<geom name="rot_part_{i}" class="world" type="box" '
                       f'size="{half[0]} {half[1]} {hz}" pos="{cx} {cy} 0" rgba="{rgba}" '
                       f'density="{OBJECT_DENSITY}"/>')
    # a pale mark on top towards the object's +x end: its yaw is visible, even for a disc
    reach = ray_extent(obj, 0.0)
    w = min(0.006, 0.6 * (obj.size[1] if obj.shape != "disc" else 0.01))
    out.append(f'<geom name="rot_mark" type="box" size="{reach * 0.3:.4f} {w:.4f} 0.0008" '
               f'pos="{reach * 0.6:.4f} 0 {hz:.4f}" contype="0" conaffinity="0" mass="0" '
               f'rgba="{MARK_RGBA}"/>')
    return "".join(out)


class RotateTask(Task):
    name = "rotate"
    description = ("rotate the object on the upturned palm counter-clockwise until its mark "
                   "points towards the fingers (a 60-120 degree turn; within 20 degrees, kept "
                   "there for 2 s) within 30 s, without dropping it")
    time_limit_s = 30.0
    catalogue = CATALOGUE
    rig = PALM_UP
    # the goal: the mark pointing along +y (towards the fingers), from a start this far clockwise
    goal_yaw = math.pi / 2
    turn_range = (math.radians(60), math.radians(120))
    goal_tol = GOAL_TOL_RAD
    hold_s = HOLD_S

    def mjcf(self, obj: ObjectSpec) -> tuple[str, str]:
        z = PALM_TOP + half_height(obj)
        return (f'<body name="rot_object" pos="0 -0.035 {z:.4f}">'
                '<freejoint name="rot_free"/>' + _geoms(obj) + '</body>', "")

    def sample_object_pose(self, world, obj: ObjectSpec, rng: np.random.Generator) -> dict[str, Any]:
        turn = float(rng.uniform(*self.turn_range))
        return {"x": float(rng.uniform(*START_X)), "y": float(rng.uniform(*START_Y)),
                "yaw": float(math.remainder(self.goal_yaw - turn, 2 * math.pi))}

    def reset(self, world, setup: EpisodeSetup) -> None:
        world.reset(setup.hand_q)
        m, d = world.model, world.data
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rot_free")
        world.rot_qadr = int(m.jnt_qposadr[joint])
        world.rot_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "rot_object")
        pose = setup.object_pose
        yaw = pose["yaw"]
        z = PALM_TOP + half_height(world.object) + 0.0005
        d.qpos[world.rot_qadr:world.rot_qadr + 7] = (
            pose["x"], pose["y"], z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        world.rot_start_yaw = float(yaw)
        world.rot_needed = float(np.mod(self.goal_yaw - yaw, 2 * math.pi))  # the turn to the goal
        world.rot_turned, world.rot_last_yaw = 0.0, float(yaw)
        world.goal_since = None  # when the object last came to the goal (success: held)
        world.rot_rest_z = PALM_TOP + half_height(world.object)
        mujoco.mj_forward(m, d)

    # -- privileged object state ---------------------------------------------------------
    def object_position(self, world) -> np.ndarray:
        return world.data.xpos[world.rot_body].copy()

    def object_yaw(self, world) -> float:
        r = world.data.xmat[world.rot_body].reshape(3, 3)
        return math.atan2(r[1, 0], r[0, 0])

    def tilt(self, world) -> float:
        r = world.data.xmat[world.rot_body].reshape(3, 3)
        return math.acos(float(np.clip(r[2, 2], -1.0, 1.0)))

    def rotation(self, world) -> float:
        """Counter-clockwise turn since the start (rad), unwrapped (can-spin turns past 180°).

        Every call adds the wrapped yaw change since the previous call; the scoring loop checks
        every 20 ms, and no object here turns by half a turn in that time.
        """
        yaw = self.object_yaw(world)
        delta = yaw - world.rot_last_yaw
        world.rot_turned += math.atan2(math.sin(delta), math.cos(delta))
        world.rot_last_yaw = yaw
        return world.rot_turned

    def in_hand(self, world) -> bool:
        """Still held: resting at palm height (not fallen towards the table) and upright."""
        z = float(world.data.xpos[world.rot_body, 2])
        return z > world.rot_rest_z - DROP_MARGIN and self.tilt(world) < MAX_TILT_RAD

    def dropped(self, world) -> bool:
        z = float(world.data.xpos[world.rot_body, 2])
        return z < world.rot_rest_z - DROP_MARGIN

    def failed(self, world) -> bool:
        return self.dropped(world)

    def goal_error(self, world) -> float:
        """How far (rad) the mark is from the goal direction, signed: > 0 still to turn
        counter-clockwise, < 0 turned past it."""
        return math.remainder(self.goal_yaw - self.object_yaw(world), 2 * math.pi)

    def at_goal(self, world) -> bool:
        """In hand with the mark within ``goal_tol`` of the goal direction (not yet held)."""
        return abs(self.goal_error(world)) <= self.goal_tol and self.in_hand(world)

    def success(self, world) -> bool:
        """At the goal and kept there for ``hold_s``: turning through the goal is not enough,
        so a policy that cannot see when it is done (and keeps turning) fails."""
        self.rotation(world)  # keep the unwrapped turn up to date (progress, object_pose)
        return self.held(world, self.at_goal(world))

    def failure(self, world) -> str:
        """"dropped" (fell off the palm), "tipped over" (on the palm but past the tilt limit,
        so it cannot count until it stands again), "turned past" (upright, turned beyond the
        goal's tolerance) or "timed out" (upright, short of the goal or not held there): the
        ways a palm-up episode fails read apart."""
        if self.dropped(world):
            return "dropped"
        if self.tilt(world) >= MAX_TILT_RAD:
            return "tipped over"
        return "turned past" if self.rotation(world) > world.rot_needed + self.goal_tol else "timed out"

    def progress(self, world) -> float:
        if not self.in_hand(world):
            return 0.0
        return float(np.clip(self.rotation(world) / world.rot_needed, 0.0, 1.0))

    def object_pose(self, world) -> dict[str, float]:
        """Privileged: object centre (m), yaw (rad) and the turn since the start (rad)."""
        x, y, z = (float(v) for v in self.object_position(world))
        return {"x": x, "y": y, "z": z, "yaw": self.object_yaw(world),
                "turned": self.rotation(world)}

    @staticmethod
    def pose_error(a, b, obj_a=None, obj_b=None) -> dict[str, float]:
        """Centre offset on the palm (mm) and yaw difference (deg, by the mark: the goal is an
        orientation, so the yaw says how far is left to turn)."""
        mm = 1000.0 * np.hypot(np.subtract(a["x"], b["x"]), np.subtract(a["y"], b["y"]))
        d = np.mod(np.subtract(a["yaw"], b["yaw"]), 2 * np.pi)
        deg = np.degrees(np.minimum(d, 2 * np.pi - d))
        return {"position_mm": mm, "yaw_deg": deg, "cost": mm + deg}

    def teacher(self, world, params: TeacherParams, rng: np.random.Generator) -> TaskTeacher:
        from holodex_cli.sim.tasks.rotate_teacher import RotateTeacher

        return RotateTeacher(self, world, params, rng)
