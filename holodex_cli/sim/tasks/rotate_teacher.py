"""The scripted teacher of ``rotate``: twist the object between two fingertips.

Each stroke takes two digits (a finger and the thumb, or two fingers) and a grip: a *couple*
(two opposite faces, each pressed off-centre so that pushing both into the object turns it
counter-clockwise, as when twisting a key) or a *pinch* (a line through the centre; friction
turns it). The tips come down beside the object, press in, move along arcs about its centre
(the object turns with them, and is carried back towards HOME by up to 8 mm), let go outwards
and lift. Every stroke is planned from the object's true pose (privileged), checked by
fingertip IK against a precomputed reach map, and the few best are tried out on a scratch copy
of the physics; the one that turns the object furthest without passing the goal, while it stays
upright in the hand, is played. Near the goal the strokes are shortened by how far the last one
turned the object per radian of sweep, so that the last ends inside the goal's window; there the
hand opens and waits until the goal has been held. Where no two-digit grip is in reach one digit
pushes alone; a grip that slipped is not used again until a stroke works. Unused digits rest open.
"""

from __future__ import annotations

import math

import numpy as np

from holodex_cli.sim import gl
from holodex_cli.sim.hand_mjcf import FINGER_JOINTS, FINGERS, TIP_RADIUS
from holodex_cli.sim.kinematics import FingerIK
from holodex_cli.sim.tasks.rotate import PALM_TOP, couples, half_height, pinches, ray_extent
from holodex_cli.sim.tasks.rotate_reach import GRID_STEP, GRID_X0, GRID_Y0, REACH_MAP
from holodex_cli.sim.teacher import REST_POSE, TaskTeacher, TeacherParams, _min_jerk

mujoco = gl.import_mujoco()

# Starting guesses for the IK of a digit's first waypoint (a curled finger, a thumb over the palm).
READY = {f: [np.array([0.0, 1.1, 1.0, 0.8]), np.array([0.0, 1.4, 0.8, 0.5])]
         for f in ("index", "middle", "ring")}
READY["thumb"] = [np.array([1.2, 0.6, 0.8, 0.8]), np.array([0.8, 1.0, 0.5, 0.5])]
PAIRS = [(a, b) for a in FINGERS for b in FINGERS if a != b]
# thumb contacts (angle about the object's centre): not front-left, where its links would
# have to cross the object
THUMB_SECTOR = (math.radians(-160), math.radians(70))
HOME = np.array([0.0, -0.044])  # where the strokes keep the object: the middle of the reach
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
    CHOICES = 4  # strokes tried out in a physics rollout before one is chosen
    FAR = 0.6  # preferred pinches: both contacts at least this fraction of the circumradius out
    MAX_SHIFT = 0.008  # a stroke carries the object at most this far back towards HOME (m)

    def __init__(self, task, world, params: TeacherParams, rng: np.random.Generator):
        super().__init__(world, params, rng)
        self.task = task
        self.ik = FingerIK(world)
        self.scratch = mujoco.MjData(world.model)
        obj = world.object
        self.hz = half_height(obj)
        self.z_pinch = PALM_TOP + min(PINCH_HEIGHT, 2 * self.hz - 0.006)
        self.z_hover = PALM_TOP + 2 * self.hz + TIP_RADIUS + self.LIFT
        circ = max(ray_extent(obj, math.radians(d)) for d in range(0, 360, 5))
        pinch = pinches(obj)
        # pinch near the object's far ends: pinched across a narrow side, a long object's ends
        # swing into the (wide) finger links beside the tips
        far = [g for g in pinch if min(np.linalg.norm(g[0][0]), np.linalg.norm(g[1][0]))
               >= self.FAR * circ]
        self.couple_list = couples(obj)
        self.grip_sets = [self.couple_list + far, self.couple_list + pinch]
        self.strokes = 0
        self.failed_plans = 0
        self.active: tuple[str, ...] = ()
        self.lift_pose: np.ndarray | None = None
        self.blocked: set[tuple[str, ...]] = set()  # pairs whose last pinch slipped
        self.last_rotation = 0.0
        self.last_sweep = 0.0
        self.remaining = math.pi  # the turn left to the goal (rad), updated before each plan
        # how far the object turned per radian of fingertip sweep in the last stroke that
        # worked (a pinched can rolls further than the tips move; a couple turns less)
        self.gain_ratio = 1.0

    # -- planning ------------------------------------------------------------------------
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

    def _tip(self, centre, yaw: float, contact, s: float, sweep: float, shift, gap: float,
             z: float) -> np.ndarray:
        """Tip centre ``gap`` outside ``contact`` (object frame) once the object has turned by
        ``s * sweep`` and moved by ``s * shift`` from (centre, yaw)."""
        point, normal = contact
        a = yaw + s * sweep
        c, sn = math.cos(a), math.sin(a)
        local = point + normal * (TIP_RADIUS + gap)
        xy = centre + s * shift + np.array([c * local[0] - sn * local[1], sn * local[0] + c * local[1]])
        return np.array([xy[0], xy[1], z])

    def _digit_points(self, centre, yaw, contact, sweep, shift):
        """Hover, clear, contact, arc..., release, lift for one digit."""
        z, zh = self.z_pinch, self.z_hover
        tip = lambda s, gap, zz: self._tip(centre, yaw, contact, s, sweep, shift, gap, zz)  # noqa: E731
        arc = [tip(s, -self.PRESS, z) for s in np.linspace(0.0, 1.0, self.STEPS + 1)]
        return ([tip(0, self.CLEAR, zh), tip(0, self.CLEAR, z)] + arc
                + [tip(1, self.CLEAR, z), tip(1, self.CLEAR, zh)])

    def _candidates(self, centre, yaw: float, sweep: float, shift, grips):
        """(margin, grip, pair) of every grip whose contacts stay inside both digits' reach."""
        out = []
        for g, grip in enumerate(grips):
            for i, (a, b) in enumerate(PAIRS):
                worst = 99
                for digit, contact in ((a, grip[0]), (b, grip[1])):
                    for s in (0.0, 0.5, 1.0):
                        p = self._tip(centre, yaw, contact, s, sweep, shift, 0.0, 0.0)
                        if digit == "thumb":
                            w = math.atan2(p[1] - centre[1], p[0] - centre[0])
                            if not THUMB_SECTOR[0] <= w <= THUMB_SECTOR[1]:
                                worst = 0
                                break
                        worst = min(worst, self._margin(digit, p))
                        if worst == 0:
                            break
                    if worst == 0:
                        break
                if worst > 0:
                    out.append((worst, g, i))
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
        plans = []
        for grips in self.grip_sets:
            plans += self._plan_grip(q_from, centre, yaw, shift, grips, self.CHOICES - len(plans))
            if grips is self.grip_sets[0] and len(plans) < self.CHOICES:
                push = self._plan_push(q_from, centre, yaw)  # before any narrow pinch
                if push is not None:
                    plans.append(push)
            if len(plans) >= self.CHOICES:
                break
        if len(plans) <= 1:
            return plans[0] if plans else None
        # try each on a scratch copy of the physics (the teacher's privileged model of the
        # world) and keep the one that turns the object furthest without passing the goal,
        # still upright in the hand
        gains = np.array([self._rollout(q_from, wp) for _, wp, _ in plans])
        # the closest to the goal: as far as possible while short of it, never past it
        score = np.where(gains <= self.remaining, gains, 2 * self.remaining - gains)
        return plans[int(np.argmax(score))]

    def _rollout(self, q_from: np.ndarray, waypoints) -> float:
        m, d = self.world.model, self.scratch
        mujoco.mj_copyData(d, m, self.world.data)
        body, adr = self.world.rot_body, self.world.actuator_ids
        yaw0 = _yaw(d, body)
        q_prev = np.array(q_from, float)
        dt = m.opt.timestep
        for q_goal, dur in zip(waypoints, _durations(len(waypoints))):
            n = max(1, int(round(dur / self.params.speed / dt / 10)))
            for k in range(n):
                s = _min_jerk((k + 1) / n)
                d.ctrl[adr] = q_prev + (q_goal - q_prev) * s
                mujoco.mj_step(m, d, nstep=10)
            q_prev = q_goal
        mujoco.mj_step(m, d, nstep=100)
        delta = _yaw(d, body) - yaw0
        gain = math.atan2(math.sin(delta), math.cos(delta))
        r = d.xmat[body].reshape(3, 3)
        held = d.xpos[body, 2] > self.world.rot_rest_z - 0.004 and r[2, 2] > math.cos(0.3)
        return gain if held else gain - 10.0

    def _fractions(self, fractions) -> list[float]:
        """The stroke fractions to try, longest first, without those that would sweep past
        the goal (the shortest is always kept): the last stroke ends at the goal."""
        gain = math.radians(self.params.stroke_deg) * self.gain_ratio  # expected turn per stroke
        keep = [f for f in fractions if gain * f <= self.remaining + 0.5 * self.task.goal_tol]
        return keep or [min(fractions)]

    def _plan_grip(self, q_from, centre, yaw, shift, grips, limit: int) -> list:
        out = []
        steps = self._fractions((1.0, 0.7, 0.45, 0.3))
        for need, fraction in [(2, f) for f in steps] + [(1, f) for f in steps if f <= 0.45]:
            sweep = math.radians(self.params.stroke_deg) * fraction
            tried = 0
            for score, g, i in self._candidates(centre, yaw, sweep, shift, grips):
                if score < need:
                    break  # at the edge of reach: a shorter stroke deeper inside first
                a, b = PAIRS[i]
                if (a, b) in self.blocked or (b, a) in self.blocked:
                    continue
                if tried >= 6:
                    break
                tried += 1
                q0 = q_from.copy()
                for f in FINGERS:
                    if f not in (a, b):
                        q0[FINGER_JOINTS[f]] = REST_POSE[FINGER_JOINTS[f]]
                ca = self._chain(a, self._digit_points(centre, yaw, grips[g][0], sweep, shift), q0)
                if ca is None:
                    continue
                cb = self._chain(b, self._digit_points(centre, yaw, grips[g][1], sweep, shift), q0)
                if cb is None:
                    continue
                waypoints = []
                for ja, jb in zip(ca[1], cb[1]):
                    q = q0.copy()
                    q[FINGER_JOINTS[a]] = ja
                    q[FINGER_JOINTS[b]] = jb
                    waypoints.append(q)
                out.append(((a, b), waypoints, sweep))
                if len(out) >= limit:
                    return out
            if out:
                return out  # the longest stroke that works (shorter ones only if none)
        return out

    def _plan_push(self, q_from: np.ndarray, centre, yaw: float):
        """One digit pushing one couple contact along its arc: turns the object (and moves it
        a little) where no two-digit grip is in reach."""
        shift = np.zeros(2)
        for fraction in self._fractions((0.7, 0.45, 0.3)):
            sweep = math.radians(self.params.stroke_deg) * fraction
            found = []
            for g, grip in enumerate(self.grip_sets[0][:len(self.couple_list)]):
                for side, contact in enumerate(grip):
                    for k, digit in enumerate(FINGERS):
                        if (digit,) in self.blocked:
                            continue
                        worst = min(self._margin(digit, self._tip(centre, yaw, contact, s, sweep,
                                                                  shift, 0.0, 0.0))
                                    for s in (0.0, 0.5, 1.0))
                        if worst > 0:
                            found.append((worst, g, side, k))
            found.sort(key=lambda c: (-c[0], c[1], c[2], c[3]))
            for worst, g, side, k in found[:6]:
                digit = FINGERS[k]
                q0 = q_from.copy()
                for f in FINGERS:
                    if f != digit:
                        q0[FINGER_JOINTS[f]] = REST_POSE[FINGER_JOINTS[f]]
                chain = self._chain(digit, self._digit_points(
                    centre, yaw, self.couple_list[g][side], sweep, shift), q0)
                if chain is None:
                    continue
                waypoints = []
                for j in chain[1]:
                    q = q0.copy()
                    q[FINGER_JOINTS[digit]] = j
                    waypoints.append(q)
                return (digit,), waypoints, sweep
        return None

    def plan(self, t: float) -> None:
        m = self.motion
        if self.task.failed(self.world):  # dropped: nothing left to do
            self.finished = True
            return
        if self.task.success(self.world):  # at the goal, held there: done
            m.pause(self.rng.uniform(0.4, 0.8))
            self.finished = True
            return
        if self.task.at_goal(self.world):  # there: let go and wait out the hold
            if self.lift_pose is not None:
                m.move(REST_POSE, 0.6, hesitate=False)  # open the hand
                self.lift_pose = None
            m.pause(0.2)
            return
        turned = self.task.rotation(self.world)
        # what is left to turn counter-clockwise (past the goal: a whole turn more)
        self.remaining = float(np.mod(self.task.goal_error(self.world), 2 * math.pi))
        if self.active:
            gained = turned - self.last_rotation
            if gained < 0.3 * self.last_sweep:  # that grip slipped: try other digits next
                self.blocked.add(self.active)
            else:
                self.blocked = set()
                self.gain_ratio = float(np.clip(gained / self.last_sweep, 0.5, 3.0))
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
        for i, (q, dur) in enumerate(zip(wp, _durations(len(wp)))):
            m.move(q, dur, hesitate=i in (0, 2))  # people pause before reaching and touching
        self.lift_pose = wp[-1]


def _durations(n: int) -> list[float]:
    """Seconds per waypoint (at speed 1): hover, clear, touch, arc..., release, lift."""
    return [0.55, 0.3, 0.3] + [0.25] * (n - 5) + [0.25, 0.25]


def _yaw(data, body: int) -> float:
    r = data.xmat[body].reshape(3, 3)
    return math.atan2(r[1, 0], r[0, 0])


__all__ = ["RotateTeacher"]
