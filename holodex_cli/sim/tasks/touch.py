"""Simple task: press a randomly placed button down with a fingertip, and hold, within 10 s.

The target (a sphere, a cube or a puck) sits on a vertical spring-loaded slider (a push
button) somewhere below the fingers, placed so that the top of it is reachable by the index,
middle or ring fingertip. The spring is preloaded against the slider's top stop, so nothing
moves until something pushes down with more than ``PRELOAD_N``. Success: for ``HOLD_S``
without a break, the button is pushed down by at least ``PRESS_DEPTH_M`` *and* a fingertip
(a ``*_tip`` geom) pushes on the target with a contact normal force of at least
``PRESS_FORCE_N`` (MuJoCo contact data, ``mj_contactForce``). A finger resting on the target or
brushing it in passing does neither; knuckles and links pressing it do not count.

Why these numbers: a policy that moves by relative joint steps (``state + a``) pushes only as
hard as its step is deep. The teacher aims its tip ``PRESS_OVERSHOOT_M`` below the
success depth and holds it there; uniform random steps of up to 0.15 rad (the random
reference) rarely push the same way for the ~3 control ticks the hold needs. Measured over 50
episodes (eval seed 7000, training objects): teacher 50/50, random 0/50, a blind replay of a
demo 5/50, state-nn 3/50 (the old "within 2 mm for 0.5 s" rule gave random actions 4/10).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from holodex_cli.sim import gl
from holodex_cli.sim.hand_mjcf import FINGER_JOINTS, FINGERS, TIP_RADIUS
from holodex_cli.sim.kinematics import FingerIK
from holodex_cli.sim.objects import ObjectSpec
from holodex_cli.sim.tasks.base import EpisodeSetup, Task
from holodex_cli.sim.teacher import REST_POSE, TaskTeacher, TeacherParams

mujoco = gl.import_mujoco()

TOUCH_DISTANCE = 0.002  # m between fingertip and target surfaces that counts as a touch
HOLD_S = 0.5  # the press must last this long without a break
PRESS_DEPTH_M = 0.005  # the button must be down by at least this much
PRESS_FORCE_N = 0.5  # ... with a fingertip pushing on it at least this hard (normal force)
TRAVEL_M = 0.012  # the slider's travel below its rest (top) stop
SPRING_N_PER_M = 120.0  # button spring stiffness
PRELOAD_N = 1.0  # spring force at rest, against the top stop
REACH_MARGIN_M = 0.004  # the sampled finger must reach this far below the pressed surface
PRESS_OVERSHOOT_M = 0.012  # the teacher aims its tip this far below the fully pressed surface
REACHING_FINGERS = ("index", "middle", "ring")


def _obj(name, shape, size, rgba, split):
    return ObjectSpec(name=name, shape=shape, size=size, rgba=rgba, split=split)


# size: sphere (radius,), cube (half side,), puck (radius, half height)
CATALOGUE = (
    _obj("red-ball", "sphere", (0.015,), (0.88, 0.12, 0.12, 1), "train"),
    _obj("blue-cube", "cube", (0.013,), (0.15, 0.3, 0.88, 1), "train"),
    _obj("orange-puck", "puck", (0.017, 0.007), (0.95, 0.55, 0.1, 1), "train"),
    _obj("green-ball", "sphere", (0.019,), (0.2, 0.72, 0.25, 1), "unseen"),
    _obj("purple-cube", "cube", (0.016,), (0.55, 0.2, 0.7, 1), "unseen"),
    _obj("yellow-puck", "puck", (0.013, 0.009), (0.92, 0.85, 0.15, 1), "unseen"),
)

_GEOM = {"sphere": "sphere", "cube": "box", "puck": "cylinder"}


def _top(obj: ObjectSpec) -> float:
    """Height of the target's top above its centre."""
    return obj.size[1] if obj.shape == "puck" else obj.size[0]


class TouchTask(Task):
    name = "touch"
    description = "push the button down 5 mm with a fingertip and hold it 0.5 s, within 10 s"
    time_limit_s = 10.0
    catalogue = CATALOGUE

    def mjcf(self, obj: ObjectSpec) -> tuple[str, str]:
        """The target on a spring-loaded vertical slider (gravity-compensated, preloaded up)."""
        size = obj.size if obj.shape != "cube" else obj.size * 3
        size_text = " ".join(f"{v:.4f}" for v in size)
        springref = PRELOAD_N / SPRING_N_PER_M  # above the top stop: the preload
        return (f'<body name="target" pos="0 0.06 0.08" gravcomp="1">'
                f'<joint name="target_slide" type="slide" axis="0 0 1" limited="true" '
                f'range="{-TRAVEL_M:.4f} 0" stiffness="{SPRING_N_PER_M}" '
                f'springref="{springref:.5f}" damping="1.5" armature="0.02"/>'
                f'<geom name="target" class="world" type="{_GEOM[obj.shape]}" size="{size_text}" '
                f'mass="0.02" rgba="{obj.rgba_text}"/></body>', "")

    def sample_object_pose(self, world, obj: ObjectSpec, rng: np.random.Generator) -> dict[str, Any]:
        """A target whose top a fingertip reaches in a random configuration of a random finger,
        and that the same finger can push down past ``PRESS_DEPTH_M``."""
        ik = FingerIK(world)
        top = _top(obj)
        for _ in range(200):
            finger = REACHING_FINGERS[int(rng.integers(len(REACHING_FINGERS)))]
            q = REST_POSE.copy()
            q[FINGER_JOINTS[finger]] = [rng.uniform(-0.3, 0.3), rng.uniform(0.3, 1.2),
                                        rng.uniform(0.2, 1.0), rng.uniform(0.1, 0.8)]
            tip = ik.forward(q)[finger]
            centre = tip - np.array([0.0, 0.0, top + TIP_RADIUS])
            if (abs(centre[0]) > 0.06 or centre[1] < 0.02 or centre[2] - top < 0.02
                    or centre[2] + top > 0.115):
                continue
            pressed = tip - np.array([0.0, 0.0, PRESS_DEPTH_M + REACH_MARGIN_M])
            if ik.solve(finger, pressed, q)[1] > 0.001:  # the press itself must be reachable
                continue
            if self._clear_of_hand(world, centre, REST_POSE, 0.015):
                return {"x": float(centre[0]), "y": float(centre[1]), "z": float(centre[2]),
                        "sampled_finger": finger}
        raise RuntimeError("could not place a reachable touch target")  # a bug, not bad input

    def _clear_of_hand(self, world, centre: np.ndarray, hand_q: np.ndarray, margin: float) -> bool:
        m, d = world.model, mujoco.MjData(world.model)
        d.qpos[world.qpos_adr] = hand_q
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")
        saved = m.body_pos[body].copy()
        m.body_pos[body] = centre
        try:
            mujoco.mj_kinematics(m, d)
            target = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "target")
            hand = [g for g in range(m.ngeom) if m.geom_conaffinity[g] == 0 and m.geom_contype[g]]
            return all(mujoco.mj_geomDistance(m, d, g, target, margin * 2, None) > margin
                       for g in hand)
        finally:
            m.body_pos[body] = saved

    def reset(self, world, setup: EpisodeSetup) -> None:
        m = world.model
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")
        p = setup.object_pose
        m.body_pos[body] = (p["x"], p["y"], p["z"])
        world.target_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "target")
        world.target_centre = np.array([p["x"], p["y"], p["z"]])
        slide = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "target_slide")
        world.press_qadr = int(m.jnt_qposadr[slide])
        world.press_since, world.press_succeeded = None, False
        world.reset(setup.hand_q)  # the slider starts at its top stop (qpos 0)

    def distance(self, world) -> float:
        """Smallest gap (m) between any fingertip and the target."""
        m, d = world.model, world.data
        return min(mujoco.mj_geomDistance(m, d, world.tip_geoms[f], world.target_geom, 0.2, None)
                   for f in FINGERS)

    def touching(self, world) -> bool:
        return self.distance(world) <= TOUCH_DISTANCE

    def depth(self, world) -> float:
        """How far (m) the button is pushed down from its top stop."""
        return max(0.0, -float(world.data.qpos[world.press_qadr]))

    def tip_force(self, world) -> float:
        """Total contact normal force (N) between the fingertip geoms and the target."""
        m, d = world.model, world.data
        tips = set(world.tip_geoms.values())
        target, total, f6 = world.target_geom, 0.0, np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            pair = (int(c.geom1), int(c.geom2))
            if target in pair and (pair[0] in tips or pair[1] in tips):
                mujoco.mj_contactForce(m, d, i, f6)
                total += abs(float(f6[0]))  # f6[0]: normal force in the contact frame
        return total

    def pressing(self, world) -> bool:
        """The button is down by ``PRESS_DEPTH_M`` with a fingertip pushing on it."""
        return self.depth(world) >= PRESS_DEPTH_M and self.tip_force(world) >= PRESS_FORCE_N

    def success(self, world) -> bool:
        """True once a fingertip has kept the button pressed for ``HOLD_S`` (checked often)."""
        if getattr(world, "press_succeeded", False):
            return True
        if not self.pressing(world):
            world.press_since = None
            return False
        if getattr(world, "press_since", None) is None:
            world.press_since = world.time
        world.press_succeeded = world.time - world.press_since >= HOLD_S - 1e-9
        return world.press_succeeded

    def progress(self, world) -> float:
        """Half for reaching the target, half for pushing it down; 1 on success."""
        if self.success(world):
            return 1.0
        reach = float(np.clip(1.0 - (self.distance(world) - TOUCH_DISTANCE) / 0.08, 0.0, 1.0))
        return round(min(0.99, 0.5 * reach + 0.49 * min(1.0, self.depth(world) / PRESS_DEPTH_M)), 4)

    def teacher(self, world, params: TeacherParams, rng: np.random.Generator) -> TaskTeacher:
        return TouchTeacher(self, world, params, rng)


class TouchTeacher(TaskTeacher):
    """Reach above the target (missing a little at first, then correcting), then press it down
    past its travel and hold; press deeper while the button is not down far enough."""

    def __init__(self, task: TouchTask, world, params: TeacherParams, rng: np.random.Generator):
        super().__init__(world, params, rng)
        self.task = task
        self.ik = FingerIK(world)
        self.stage = 0

    def _best_finger(self, points: list[np.ndarray], q_from: np.ndarray):
        best = None
        for finger in REACHING_FINGERS:
            q, chain, worst = np.array(q_from, float), [], 0.0
            for p in points:
                q, err = self.ik.solve(finger, p, q)
                worst = max(worst, err)
                chain.append(q.copy())
            cost = worst * 100 + 0.02 * float(np.abs(chain[-1] - q_from).sum())
            if best is None or cost < best[0]:
                best = (cost, finger, chain, worst)
        return best[1:]

    def plan(self, t: float) -> None:
        m, rng = self.motion, self.rng
        if self.task.success(self.world):
            m.pause(rng.uniform(0.3, 0.7))
            self.finished = True
            return
        top = _top(self.world.object)
        surface = self.world.target_centre + np.array([0, 0, top + TIP_RADIUS])  # tip on top
        press = surface - np.array([0, 0, PRESS_DEPTH_M + PRESS_OVERSHOOT_M])
        hover = surface + np.array([0, 0, 0.019])
        if self.stage == 0:
            miss = rng.normal(size=3) * np.array([1, 1, 0.3])
            miss *= self.params.aim_error_m / max(np.linalg.norm(miss), 1e-9)
            finger, (first, above, down), _ = self._best_finger([hover + miss, hover, press],
                                                                m.end_pose)
            self.finger = finger
            m.move(first, 0.75)
            m.move(above, 0.35)
            m.move(down, 0.5)
        elif self.task.pressing(self.world):  # hold still until the press has lasted long enough
            m.pause(0.15)
        elif self.stage < 6:  # not pressed far enough yet: push a little further
            q, _ = self.ik.solve(self.finger, press - np.array([0, 0, 0.005 * self.stage]),
                                 m.end_pose)
            m.move(q, 0.3, hesitate=False)
        else:
            m.pause(0.5)
        self.stage += 1
