"""Contact-rich task: turn a handle on a spindle to its post, either way, and hold it there.

The object (a single handle: a lever, a tee or a knob; the shape code also builds multi-spoke
bars, crosses and valves) turns on a vertical spindle below the fingers, with enough friction
and damping that it stops close to where the finger leaves it. A post (a narrow panel facing
the spindle, below the spokes) stands beside it, 60-150 degrees from the handle's start,
counter-clockwise or clockwise (random per episode); the post and the spindle's stem are white
when the turn is counter-clockwise and black when it is clockwise: the cameras show which way
to turn and how far, the joint state does not (the stem's colour is there for the encoder:
the post alone is small in a 64-pixel frame; docs/results.md). Success: the handle within 20
degrees of the post for 2 s, within 30 s. The episode fails once the handle has turned 90
degrees the wrong way. The spindle's position and the handle's angle (over the whole turn) are
random per episode too.

Why this rule (docs/results.md): with the earlier rule (turn 90 degrees counter-clockwise,
reaching it was enough) a fingertip sweeping at spoke height caught the handle wherever it
pointed, every push turned it the right way, and the blind references succeeded (development
seeds: state-nn 41/50, replay 20/50). Here a blind policy cannot tell which way to turn nor
where to stop (report seeds: state-nn 4 and 11 of 50, replay 3 and 1, training / unseen).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from holodex_cli.sim import gl, scene
from holodex_cli.sim.hand_mjcf import FINGER_JOINTS, JOINT_LIMITS, TIP_RADIUS
from holodex_cli.sim.kinematics import FingerIK
from holodex_cli.sim.objects import ObjectSpec
from holodex_cli.sim.tasks.base import EpisodeSetup, Task
from holodex_cli.sim.teacher import REST_POSE, TaskTeacher, TeacherParams

mujoco = gl.import_mujoco()

SPOKES = {"bar": 2, "cross": 4, "tri": 3, "knob": 1, "lever": 1, "tee": 1}
SPINDLE_HEIGHT = 0.072  # spoke mid-plane (m); the palm is at 0.16
SPINDLE_CENTER = (0.0, 0.0525)
# Half-ranges (m) of the spindle's random placement. Wide enough that a blind replay of a demo
# (or the nearest joint state) pushes at the wrong place: the policy has to look.
SPINDLE_RANGE = (0.015, 0.01)
GOAL_RANGE_DEG = (60.0, 150.0)  # the post's angle from the handle's start, either way
GOAL_TOL_RAD = math.radians(20.0)  # success: the handle this close to the post ...
HOLD_S = 2.0  # ... for this long
WRONG_WAY_RAD = math.radians(90.0)  # turned this far the other way: the episode fails
SPIN_FRICTION = 0.03  # hinge damping and friction loss (at 0.01 a push sized 41-44 deg turned it up to 97)
POST_GAP = 0.010  # the post stands this far beyond the handle's end (m), below the spokes
POST_HALF = (0.0025, 0.009)  # the post's half-thickness (radial) and half-width (m): a panel
POST_RGBA = {1.0: (0.97, 0.97, 0.97, 1.0), -1.0: (0.08, 0.08, 0.08, 1.0)}  # post and stem, by the turn's sign

# The three cameras look down on the spindle from between the table and the fingers (front-left,
# right, front), where the handle's angle (what a policy must see) is large in view and the
# hand's rest pose is out of frame; a pushing fingertip comes into view. Measured with the
# palm-down rig's hand-dominated views, retrieval was no better than picking a random demo.
RIG = scene.RigLayout("palm-down-spindle", scene.HAND_POS, scene.HAND_XYAXES, (
    scene.CameraPose("cam_1", (-0.12, 0.11, 0.12), (0.0, 0.05, 0.058), 44.0),
    scene.CameraPose("cam_2", (0.13, 0.085, 0.12), (0.0, 0.05, 0.058), 44.0),
    scene.CameraPose("cam_3", (-0.05, 0.20, 0.125), (0.0, 0.05, 0.058), 44.0),
))


def _spin(name, shape, size, rgba, split):
    return ObjectSpec(name=name, shape=shape, size=size, rgba=rgba, split=split)


# size = (handle length from the axis, handle half-width, handle half-height). Every object has
# a single handle, so its angle (random per episode over the full turn) decides where a finger
# must push: a blind push lands on it by chance only.
CATALOGUE = (
    _spin("red-lever", "lever", (0.046, 0.0065, 0.010), (0.85, 0.15, 0.12, 1), "train"),
    _spin("blue-tee", "tee", (0.044, 0.006, 0.010), (0.15, 0.3, 0.85, 1), "train"),
    _spin("orange-knob", "knob", (0.046, 0.006, 0.009), (0.95, 0.55, 0.1, 1), "train"),
    _spin("green-lever", "lever", (0.050, 0.008, 0.011), (0.2, 0.7, 0.25, 1), "unseen"),
    _spin("yellow-knob", "knob", (0.042, 0.0055, 0.009), (0.92, 0.85, 0.15, 1), "unseen"),
    _spin("purple-tee", "tee", (0.048, 0.0065, 0.010), (0.55, 0.2, 0.7, 1), "unseen"),
)


class SpinTask(Task):
    name = "spin"
    description = "turn the handle to its post (either way) and hold it there within 30 s"
    time_limit_s = 30.0
    hold_s = HOLD_S
    catalogue = CATALOGUE
    rig = RIG

    def mjcf(self, obj: ObjectSpec) -> tuple[str, str]:
        length, hw, hh = obj.size[:3]
        n = SPOKES[obj.shape]
        geoms = []
        for k in range(n):
            a = 2 * math.pi * k / n
            geoms.append(
                f'<geom name="spoke_{k}" class="world" type="box" size="{length / 2:.4f} {hw} {hh}" '
                f'pos="{length / 2 * math.cos(a):.5f} {length / 2 * math.sin(a):.5f} 0" '
                f'euler="0 0 {a:.6f}" rgba="{obj.rgba_text}"/>')
        if obj.shape == "tee":  # a crossbar at the handle's end
            geoms.append(f'<geom name="tee" class="world" type="box" size="0.004 {2 * hw:.4f} {hh}" '
                         f'pos="{length - 0.004:.4f} 0 0" rgba="{obj.rgba_text}"/>')
        if obj.shape == "knob":
            geoms.append(f'<geom name="hub" class="world" type="cylinder" size="0.022 0.006" '
                         f'pos="0 0 {-hh + 0.002:.4f}" rgba="{obj.rgba_text}"/>')
        else:
            geoms.append(f'<geom name="hub" class="world" type="cylinder" size="{hw + 0.004} {hh}" '
                         f'rgba="{obj.rgba_text}"/>')
        # a pale mark on spoke 0 so that the pose of symmetric objects is visible
        geoms.append(f'<geom name="mark" type="box" size="0.006 {hw * 0.7:.4f} 0.0008" '
                     f'pos="{length * 0.75:.4f} 0 {hh:.4f}" contype="0" conaffinity="0" '
                     'rgba="0.95 0.95 0.95 1"/>')
        post = SPINDLE_HEIGHT - 0.015
        goal_h = SPINDLE_HEIGHT - 0.012  # the goal post's top stays below the spokes
        x, y = SPINDLE_CENTER
        body = (
            f'<body name="spin_base" pos="{x} {y} 0">'
            f'<geom name="spin_post" class="world" type="cylinder" size="0.006 {post / 2:.4f}" '
            f'pos="0 0 {post / 2:.4f}" rgba="0.45 0.45 0.48 1"/>'
            f'<body name="spin_goal" pos="{length + POST_GAP:.4f} 0 0">'
            f'<geom name="goal_post" type="box" size="{POST_HALF[0]} {POST_HALF[1]} {goal_h / 2:.4f}" '
            f'pos="0 0 {goal_h / 2:.4f}" '
            f'contype="0" conaffinity="0" rgba="{" ".join(map(str, POST_RGBA[1.0]))}"/></body>'
            f'<body name="spinner" pos="0 0 {SPINDLE_HEIGHT}">'
            f'<joint name="spin_hinge" type="hinge" axis="0 0 1" damping="{SPIN_FRICTION}" '
            f'frictionloss="{SPIN_FRICTION}" armature="0.0002"/>'
            + "".join(geoms) + "</body></body>")
        return body, ""

    def sample_object_pose(self, world, obj: ObjectSpec, rng: np.random.Generator) -> dict[str, Any]:
        x, y = SPINDLE_CENTER
        pose = {"x": x + float(rng.uniform(-SPINDLE_RANGE[0], SPINDLE_RANGE[0])),
                "y": y + float(rng.uniform(-SPINDLE_RANGE[1], SPINDLE_RANGE[1])),
                "angle": float(rng.uniform(0, 2 * math.pi))}
        way = 1.0 if rng.uniform() < 0.5 else -1.0
        pose["goal"] = pose["angle"] + way * math.radians(float(rng.uniform(*GOAL_RANGE_DEG)))
        return pose

    def reset(self, world, setup: EpisodeSetup) -> None:
        world.reset(setup.hand_q)
        m, d = world.model, world.data
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "spin_base")
        m.body_pos[base, :2] = (setup.object_pose["x"], setup.object_pose["y"])
        hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "spin_hinge")
        world.spin_qadr = int(m.jnt_qposadr[hinge])
        d.qpos[world.spin_qadr] = setup.object_pose["angle"]
        world.spin_start = float(setup.object_pose["angle"])
        world.spin_center = np.array([setup.object_pose["x"], setup.object_pose["y"]])
        goal = float(setup.object_pose["goal"])
        world.spin_goal = goal
        world.spin_way = 1.0 if goal > world.spin_start else -1.0
        world.goal_since = None
        post = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "spin_goal")
        r = world.object.size[0] + POST_GAP
        m.body_pos[post, :2] = (r * math.cos(goal), r * math.sin(goal))
        m.body_quat[post] = (math.cos(goal / 2), 0.0, 0.0, math.sin(goal / 2))  # facing the spindle
        for geom in ("goal_post", "spin_post"):  # the post and the stem: which way to turn
            m.geom_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, geom)] = POST_RGBA[world.spin_way]
        mujoco.mj_forward(m, d)

    def rotation(self, world) -> float:
        """Counter-clockwise rotation since the start (rad)."""
        return float(world.data.qpos[world.spin_qadr]) - world.spin_start

    def goal_error(self, world) -> float:
        """How far (rad) the handle still has to turn to the post: > 0 counter-clockwise."""
        return world.spin_goal - float(world.data.qpos[world.spin_qadr])

    def success(self, world) -> bool:
        """At the post and kept there for ``hold_s``: turning through it is not enough."""
        return self.held(world, abs(self.goal_error(world)) <= GOAL_TOL_RAD)

    def failed(self, world) -> bool:
        """Turned ``WRONG_WAY_RAD`` away from the post."""
        return world.spin_way * self.rotation(world) < -WRONG_WAY_RAD

    def failure(self, world) -> str:
        """"wrong way", "turned past" (beyond the post's tolerance) or "timed out"."""
        if self.failed(world):
            return "wrong way"
        return "turned past" if world.spin_way * self.goal_error(world) < -GOAL_TOL_RAD else "timed out"

    def object_pose(self, world) -> dict[str, float]:
        """Privileged: spindle position (m), the handle's angle and the post's (rad, unwrapped)."""
        return {"x": float(world.spin_center[0]), "y": float(world.spin_center[1]),
                "angle": float(world.data.qpos[world.spin_qadr]), "goal": float(world.spin_goal)}

    @staticmethod
    def pose_error(a, b, obj_a=None, obj_b=None) -> dict[str, Any]:
        """Spindle offset (mm), handle angle difference (deg, modulo the object's symmetry) and,
        where both poses have a post, how differently far each post is from its handle (deg,
        signed turns compared: a post the other way round is 120 degrees off or more).

        ``b`` may hold arrays (one entry per demo frame) with ``obj_b`` a list of objects.
        """
        def spokes(o):
            return SPOKES.get(getattr(o, "shape", "lever"), 1)

        n_b = (np.array([spokes(o) for o in obj_b]) if isinstance(obj_b, (list, tuple))
               else spokes(obj_b))
        period = 2 * np.pi / np.minimum(spokes(obj_a), n_b)
        d = np.mod(np.subtract(a["angle"], b["angle"]), period)
        deg = np.degrees(np.minimum(d, period - d))
        mm = 1000.0 * np.hypot(np.subtract(a["x"], b["x"]), np.subtract(a["y"], b["y"]))
        out = {"position_mm": mm, "angle_deg": deg, "cost": mm + deg}
        if "goal" in a and "goal" in b:
            to_go = np.degrees(np.abs(np.subtract(np.subtract(a["goal"], a["angle"]),
                                                  np.subtract(b["goal"], b["angle"]))))
            out["goal_deg"] = to_go
            out["cost"] = out["cost"] + to_go
        return out

    def progress(self, world) -> float:
        """The fraction of the turn to the post made so far (the right way)."""
        need = abs(world.spin_goal - world.spin_start)
        return float(np.clip(world.spin_way * self.rotation(world) / need, 0.0, 1.0))

    def teacher(self, world, params: TeacherParams, rng: np.random.Generator) -> TaskTeacher:
        return SpinTeacher(self, world, params, rng)


def _raised(q: np.ndarray, finger: str, amount: float = 0.45) -> np.ndarray:
    """``q`` with ``finger`` turned up about its knuckle only.

    Lowering the knuckle joint alone lifts a fingertip that is in front of and below the
    knuckle; uncurling the outer joints would first swing the tip down into the object.
    """
    out = q.copy()
    j = FINGER_JOINTS[finger][1]
    out[j] = max(JOINT_LIMITS[j, 0], q[j] - amount)
    return out


class SpinTeacher(TaskTeacher):
    """Pushes the handle towards the post with one fingertip along an arc, lifts, and repeats;
    each push sized to 80% of the turn left (at most the demonstrator's ``stroke_deg``), and
    still once the handle is near the post."""

    CLEARANCE = 0.006  # gap between fingertip and spoke before the push (m)
    REACH_TOL = 0.004  # an IK solution this far from its point counts as out of reach (m)
    FINGERS = ("middle", "index", "ring")
    STILL_RAD = 0.6 * GOAL_TOL_RAD  # this close to the post: hold still until success
    STROKE_SHARE = 0.8  # a push aims at this share of the turn left

    def __init__(self, task: SpinTask, world, params: TeacherParams, rng: np.random.Generator):
        super().__init__(world, params, rng)
        self.task = task
        self.ik = FingerIK(world)
        length, hw, hh = world.object.size[:3]
        self.n_spokes = SPOKES[world.object.shape]
        self.radius = max(length - 0.009, hw + TIP_RADIUS + 0.012)  # tip-centre circle
        self.hw, self.hh = hw, hh
        self.strokes = 0
        self.failed_plans = 0
        self.active: str | None = None  # finger that made the last push

    def _point(self, theta: float, z: float) -> np.ndarray:
        c = self.world.spin_center
        return np.array([c[0] + self.radius * math.cos(theta),
                         c[1] + self.radius * math.sin(theta), z])

    def _plan_stroke(self, q_from: np.ndarray, way: float, stroke_deg: float):
        """Best (finger, joint waypoints) for one push ``way`` (+1 counter-clockwise, -1
        clockwise) by ``stroke_deg``, or None when nothing is reachable."""
        phi = float(self.world.data.qpos[self.world.spin_qadr])
        touch = math.asin(min(0.95, (self.hw + TIP_RADIUS) / self.radius))
        start = math.asin(min(0.97, (self.hw + TIP_RADIUS + self.CLEARANCE) / self.radius))
        z_push = SPINDLE_HEIGHT + 0.001
        z_hover = SPINDLE_HEIGHT + self.hh + TIP_RADIUS + 0.005
        for fraction in (1.0, 0.6, 0.35):  # shorter pushes where a full one is out of reach
            sweep = math.radians(stroke_deg) * fraction + (start - touch)
            best = None
            for k in range(self.n_spokes):
                t0 = phi + 2 * math.pi * k / self.n_spokes - way * start
                arc = [t0 + way * sweep * s for s in np.linspace(0.0, 1.0, 5)]
                points = ([self._point(t0, z_hover), self._point(t0, z_push)]
                          + [self._point(a, z_push) for a in arc[1:]]
                          + [self._point(arc[-1], z_hover)])
                for finger in self.FINGERS:
                    found = self._solve_chain(finger, points, q_from)
                    if found is None:
                        continue
                    worst, waypoints = found
                    cost = worst * 100 + 0.05 * float(np.abs(waypoints[1] - REST_POSE).sum())
                    if best is None or cost < best[0]:
                        best = (cost, finger, waypoints)
            if best is not None:
                return best[1:]
        return None

    def _solve_chain(self, finger: str, points, q_from: np.ndarray):
        q = np.array(q_from, float)  # the other fingers stay where they are
        waypoints, worst = [], 0.0
        for p in points:
            q, err = self.ik.solve(finger, p, q)
            worst = max(worst, err)
            if worst > self.REACH_TOL:
                return None
            waypoints.append(q.copy())
        return worst, waypoints

    def plan(self, t: float) -> None:
        m = self.motion
        if self.active is not None:  # lift the last finger clear of the spokes first
            m.move(_raised(m.end_pose, self.active), 0.3, hesitate=False)
            self.active = None
        if self.task.success(self.world):
            m.pause(self.rng.uniform(0.4, 0.8))
            self.finished = True
            return
        left = self.task.goal_error(self.world)
        if abs(left) <= self.STILL_RAD:  # at the post: hold it there
            m.pause(0.5)
            return
        stroke = min(self.params.stroke_deg, self.STROKE_SHARE * math.degrees(abs(left)))
        plan = self._plan_stroke(m.end_pose, 1.0 if left > 0 else -1.0, stroke)
        if plan is None:  # nothing reachable from here: wait (the episode will time out)
            self.failed_plans += 1
            m.pause(0.5)
            return
        finger, wp = plan
        self.strokes += 1
        self.active = finger
        hover, contact, *arc, lift = wp
        m.move(_raised(hover, finger), 0.45)
        m.move(hover, 0.3, hesitate=False)
        m.move(contact, 0.35)
        for q in arc:
            m.move(q, 0.22, hesitate=False)
        m.move(lift, 0.3, hesitate=False)
