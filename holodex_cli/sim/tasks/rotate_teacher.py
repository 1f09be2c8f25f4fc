"""The scripted teacher of ``rotate``: pinch the object between two fingertips and twist it.

Each stroke picks two digits (a finger and the thumb, or two fingers) and a pinch line through
the object's centre at one of the shape's pinch angles: the tips come down beside the object,
press in from both sides, move along arcs about the object's centre (so the object turns with
them, counter-clockwise), let go outwards and lift. The plan reads the object's true pose
(privileged) before every stroke and is checked by fingertip IK; unused digits are parked.
"""

from __future__ import annotations

import math

import numpy as np

from holodex_cli.sim.hand_mjcf import FINGER_JOINTS, FINGERS, TIP_RADIUS
from holodex_cli.sim.kinematics import FingerIK
from holodex_cli.sim.tasks.rotate import GOAL_RAD, PALM_TOP, half_height, pinch_angles, ray_extent
from holodex_cli.sim.tasks.rotate_reach import GRID_STEP, GRID_X0, GRID_Y0, REACH_MAP
from holodex_cli.sim.teacher import REST_POSE, TaskTeacher, TeacherParams

# Starting guesses for the IK of a digit's first waypoint (a curled finger, a thumb over the palm).
READY = {f: [np.array([0.0, 1.1, 1.0, 0.8]), np.array([0.0, 1.4, 0.8, 0.5])]
         for f in ("index", "middle", "ring")}
READY["thumb"] = [np.array([1.2, 0.6, 0.8, 0.8]), np.array([0.8, 1.0, 0.5, 0.5])]
PAIRS = [(a, b) for a in FINGERS for b in FINGERS if a != b]
THUMB_SECTOR = (math.radians(-160), math.radians(70))  # thumb contacts: right of the object
HOME = np.array([0.0, -0.036])  # where the strokes keep the object: the middle of the reach
PINCH_HEIGHT = 0.022  # fingertip centres this far above the palm while pinching (m)


def _margins() -> dict[str, np.ndarray]:
    """Per digit and grid cell, how many cells deep inside its reach the cell lies (0: out)."""
    out = {}
    for digit, rows in REACH_MAP.items():
        cur = np.array([[c == "#" for c in r] for r in rows])
        depth = np.zeros(cur.shape, int)
        for _ in range(6):
            depth += cur
            pad = np.pad(cur, 1)
            cur = cur & pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
        out[digit] = depth
    return out


MARGINS = _margins()


class RotateTeacher(TaskTeacher):
    PRESS = 0.005  # tip target this far inside the object's outline (the squeeze)
    CLEAR = 0.008  # radial gap before the press and after the release (m)
    LIFT = 0.004  # hover this far above the object's top (tip bottom)
    REACH_TOL = 0.002  # contact waypoints (m)
    APPROACH_TOL = 0.007  # hover and clear waypoints: only need to be near
    STEPS = 4  # arc waypoints per stroke
    FAR = 0.6  # preferred pinches: both contacts at least this fraction of the circumradius out
    MAX_SHIFT = 0.008  # a stroke carries the object at most this far back towards HOME (m)

    def __init__(self, task, world, params: TeacherParams, rng: np.random.Generator):
        super().__init__(world, params, rng)
        self.task = task
        self.ik = FingerIK(world)
        obj = world.object
        self.hz = half_height(obj)
        self.z_pinch = PALM_TOP + min(PINCH_HEIGHT, 2 * self.hz - 0.006)
        self.z_hover = PALM_TOP + 2 * self.hz + TIP_RADIUS + self.LIFT
        angles = pinch_angles(obj)
        self.extent = {round(a, 6): ray_extent(obj, a) for a in angles}
        # pinch near the object's far ends: pinched across a narrow side, a long object's ends
        # swing into the (wide) finger links beside the tips
        circ = max(ray_extent(obj, math.radians(d)) for d in range(0, 360, 5))
        wide = [a for a in angles
                if min(self.extent[round(a, 6)], ray_extent(obj, a + math.pi)) >= self.FAR * circ]
        self.angle_sets = [wide, angles] if len(wide) < len(angles) else [angles]
        self.strokes = 0
        self.failed_plans = 0
        self.active: tuple[str, ...] = ()
        self.lift_pose: np.ndarray | None = None
        self.blocked: set[tuple[str, ...]] = set()  # pairs whose last pinch slipped
        self.last_rotation = 0.0
        self.last_sweep = 0.0

    # -- planning ------------------------------------------------------------------------
    def _contact(self, centre, psi: float, radius: float, z: float) -> np.ndarray:
        return np.array([centre[0] + radius * math.cos(psi), centre[1] + radius * math.sin(psi), z])

    def _margin(self, digit: str, p) -> int:
        depth = MARGINS[digit]
        ix = int(round((p[0] - GRID_X0) / GRID_STEP))
        iy = int(round((p[1] - GRID_Y0) / GRID_STEP))
        if 0 <= iy < depth.shape[0] and 0 <= ix < depth.shape[1]:
            return int(depth[iy, ix])
        return 0

    def _chain(self, digit: str, points, q_base: np.ndarray):
        """IK along ``points`` for one digit; (worst error, joint vectors) or None."""
        best = None
        for guess in READY[digit]:
            q = q_base.copy()
            q[FINGER_JOINTS[digit]] = guess
            out, worst = [], 0.0
            n = len(points)
            for i, p in enumerate(points):
                q, err = self.ik.solve(digit, p, q, iterations=30)
                contact = 2 <= i < n - 2
                if err > (self.REACH_TOL if contact else self.APPROACH_TOL):
                    break
                if contact:
                    worst = max(worst, err)
                out.append(q[FINGER_JOINTS[digit]].copy())
            else:
                if best is None or worst < best[0]:
                    best = (worst, out)
                if worst < 1e-3:
                    break
        return best

    def _digit_points(self, centre, psi, sweep, radius, shift):
        """Hover, clear, contact, arc..., release, lift: the object turns by ``sweep`` about
        its centre while the centre moves by ``shift`` (back towards HOME)."""
        r_touch = radius + TIP_RADIUS - self.PRESS
        r_clear = radius + TIP_RADIUS + self.CLEAR
        z, zh = self.z_pinch, self.z_hover
        steps = np.linspace(0.0, 1.0, self.STEPS + 1)
        arc = [self._contact(centre + s * shift, psi + sweep * s, r_touch, z) for s in steps]
        end, last = centre + shift, psi + sweep
        return ([self._contact(centre, psi, r_clear, zh), self._contact(centre, psi, r_clear, z)]
                + arc + [self._contact(end, last, r_clear, z), self._contact(end, last, r_clear, zh)])

    def _candidates(self, centre, yaw: float, sweep: float, shift, angles):
        """(margin, theta, pair) of every pinch whose arcs lie inside both digits' reach."""
        out = []
        for theta in angles:
            psi = yaw + theta
            ra = self.extent[round(theta, 6)] + TIP_RADIUS
            rb = ray_extent(self.world.object, theta + math.pi) + TIP_RADIUS
            for i, (a, b) in enumerate(PAIRS):
                worst = 99
                for digit, start, r in ((a, psi, ra), (b, psi + math.pi, rb)):
                    for s in (0.0, 0.5, 1.0):
                        ang = start + sweep * s
                        if digit == "thumb":
                            w = math.atan2(math.sin(ang), math.cos(ang))
                            if not THUMB_SECTOR[0] <= w <= THUMB_SECTOR[1]:
                                worst = 0
                        p = self._contact(centre + s * shift, ang, r, 0)
                        worst = min(worst, self._margin(digit, p))
                        if worst == 0:
                            break
                    if worst == 0:
                        break
                if worst > 0:
                    out.append((worst, theta, i))
        out.sort(key=lambda c: (-c[0], c[1], c[2]))
        return out

    def _plan_stroke(self, q_from: np.ndarray):
        pos = self.task.object_position(self.world)
        yaw = self.task.object_yaw(self.world)
        centre = pos[:2]
        shift = HOME - centre
        norm = float(np.linalg.norm(shift))
        if norm > self.MAX_SHIFT:
            shift *= self.MAX_SHIFT / norm
        passes = [(angles, need, fraction) for angles in self.angle_sets
                  for need, fraction in [(2, f) for f in (1.0, 0.7, 0.45, 0.3)] + [(1, 0.45), (1, 0.3)]]
        for angles, need, fraction in passes:
            sweep = math.radians(self.params.stroke_deg) * fraction
            tried = 0
            for score, theta, i in self._candidates(centre, yaw, sweep, shift, angles):
                if score < need:
                    break  # at the edge of reach: a shorter stroke deeper inside first
                a, b = PAIRS[i]
                if (a, b) in self.blocked or (b, a) in self.blocked:
                    continue
                if tried >= 6:
                    break
                tried += 1
                psi = yaw + theta
                ra = self.extent[round(theta, 6)]
                rb = ray_extent(self.world.object, theta + math.pi)
                q0 = q_from.copy()
                for f in FINGERS:
                    if f not in (a, b):
                        q0[FINGER_JOINTS[f]] = REST_POSE[FINGER_JOINTS[f]]
                ca = self._chain(a, self._digit_points(centre, psi, sweep, ra, shift), q0)
                if ca is None:
                    continue
                cb = self._chain(b, self._digit_points(centre, psi + math.pi, sweep, rb, shift), q0)
                if cb is None:
                    continue
                waypoints = []
                for ja, jb in zip(ca[1], cb[1]):
                    q = q0.copy()
                    q[FINGER_JOINTS[a]] = ja
                    q[FINGER_JOINTS[b]] = jb
                    waypoints.append(q)
                return (a, b), waypoints, sweep
        return None

    def plan(self, t: float) -> None:
        m = self.motion
        if self.task.failed(self.world):  # dropped: nothing left to do
            self.finished = True
            return
        if self.task.success(self.world):
            if self.lift_pose is not None:
                m.move(_park(self.lift_pose), 0.6, hesitate=False)
                self.lift_pose = None
            m.pause(self.rng.uniform(0.4, 0.8))
            self.finished = True
            return
        turned = self.task.rotation(self.world)
        if self.active:
            gained = turned - self.last_rotation
            if gained < 0.3 * self.last_sweep:  # that pinch slipped: try other digits next
                self.blocked = {self.active}
            elif gained > 0:
                self.blocked = set()
        self.last_rotation = turned
        plan = self._plan_stroke(m.end_pose)
        if plan is None and self.blocked:
            self.blocked = set()
            plan = self._plan_stroke(m.end_pose)
        if plan is None:
            self.active = ()
            self.failed_plans += 1
            m.pause(0.5)
            return
        pair, wp, self.last_sweep = plan
        self.strokes += 1
        self.active = pair
        hover, below, *arc, release, lift = wp
        m.move(hover, 0.55)
        m.move(below, 0.3, hesitate=False)
        m.move(arc[0], 0.3)
        for q in arc[1:]:
            m.move(q, 0.25, hesitate=False)
        m.move(release, 0.25, hesitate=False)
        m.move(lift, 0.25, hesitate=False)
        self.lift_pose = lift


def _park(q: np.ndarray) -> np.ndarray:
    """Every digit back at rest (open hand)."""
    return REST_POSE.copy()


__all__ = ["GOAL_RAD", "RotateTeacher"]
