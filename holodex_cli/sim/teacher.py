"""The scripted teacher's motion: human-like joint trajectories the task planners fill in.

A teleoperator's hand does not move like a robot: speed varies from demo to demo, the hand
trembles a little, and people pause before committing to a contact. ``TeacherParams`` holds
one demonstrator's style (sampled per episode); ``Motion`` turns planned joint-space goals into
minimum-jerk segments with those variations. The target is a pure function of time (noise is a
sum of fixed sinusoids), so querying at 50 Hz while recording or at 5 Hz in the scoring loop
gives the same trajectory.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from holodex_cli.sim.hand_mjcf import JOINT_LIMITS

# A relaxed open hand above the workspace: fingers almost straight, thumb tucked back.
REST_POSE = np.array([0.0, 0.12, 0.12, 0.08] * 3 + [0.45, 0.15, 0.15, 0.1])


@dataclass(frozen=True)
class TeacherParams:
    """One demonstrator's style; stored in every recording's metadata."""

    speed: float = 1.0  # > 1 is faster
    noise_rad: float = 0.006  # amplitude of the joint tremor
    hesitation_prob: float = 0.25  # chance of a pause before a segment
    hesitation_s: float = 0.35  # mean pause length
    reaction_s: float = 0.4  # delay before the first move
    aim_error_m: float = 0.006  # first reach misses by about this much, then corrects
    stroke_deg: float = 40.0  # spin: rotation attempted per push

    def to_dict(self) -> dict[str, Any]:
        return {k: round(v, 5) if isinstance(v, float) else v for k, v in asdict(self).items()}


def sample_params(rng: np.random.Generator) -> TeacherParams:
    return TeacherParams(
        speed=float(rng.uniform(0.75, 1.35)),
        noise_rad=float(rng.uniform(0.002, 0.01)),
        hesitation_prob=float(rng.uniform(0.1, 0.4)),
        hesitation_s=float(rng.uniform(0.15, 0.6)),
        reaction_s=float(rng.uniform(0.2, 0.7)),
        aim_error_m=float(rng.uniform(0.0, 0.012)),
        stroke_deg=float(rng.uniform(34.0, 46.0)),
    )


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Motion:
    """A queue of joint-space segments, evaluated as a function of time."""

    def __init__(self, q0: np.ndarray, params: TeacherParams, rng: np.random.Generator,
                 start_time: float = 0.0):
        self.params = params
        self.rng = rng
        self._segments: list[tuple[float, float, np.ndarray, np.ndarray]] = []  # t0, t1, qa, qb
        self._end_q = np.array(q0, float)
        self._end_t = float(start_time)
        n = len(q0)
        self._freq = rng.uniform(0.4, 2.5, size=(3, n))
        self._phase = rng.uniform(0, 2 * np.pi, size=(3, n))
        self._amp = rng.uniform(0.5, 1.0, size=(3, n)) / 3.0

    @property
    def end_pose(self) -> np.ndarray:
        return self._end_q.copy()

    def pause(self, duration: float) -> None:
        self._push(self._end_q, max(0.0, duration))

    def move(self, goal: np.ndarray, duration: float, *, hesitate: bool = True) -> None:
        """Move to ``goal`` in about ``duration`` seconds at the demonstrator's speed."""
        p = self.params
        if hesitate and self.rng.random() < p.hesitation_prob:
            self.pause(self.rng.exponential(p.hesitation_s))
        d = duration / p.speed * self.rng.uniform(0.85, 1.15)
        self._push(np.clip(goal, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]), max(d, 0.05))

    def _push(self, goal: np.ndarray, duration: float) -> None:
        t0, t1 = self._end_t, self._end_t + duration
        self._segments.append((t0, t1, self._end_q.copy(), np.array(goal, float)))
        self._end_q = np.array(goal, float)
        self._end_t = t1

    def idle(self, t: float) -> bool:
        return t >= self._end_t

    def restart_at(self, t: float) -> None:
        """Let the next planned segment start at ``t`` (if the plan ran dry earlier)."""
        self._end_t = max(self._end_t, t)

    def command(self, t: float) -> np.ndarray:
        while self._segments and self._segments[0][1] <= t and len(self._segments) > 1:
            self._segments.pop(0)
        q = self._end_q.copy()
        for t0, t1, qa, qb in self._segments:
            if t < t0:
                q = qa.copy()
                break
            if t < t1:
                q = qa + (qb - qa) * _min_jerk((t - t0) / (t1 - t0))
                break
        tremor = (self._amp * np.sin(2 * np.pi * self._freq * t + self._phase)).sum(axis=0)
        q = q + self.params.noise_rad * tremor
        return np.clip(q, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])


class TaskTeacher:
    """Base of the per-task scripted teachers: ``command(t)`` replans when the motion runs dry."""

    def __init__(self, world, params: TeacherParams, rng: np.random.Generator):
        self.world = world
        self.params = params
        self.rng = rng
        self.motion = Motion(world.joint_positions(), params, rng, start_time=world.time)
        self.motion.pause(params.reaction_s)
        self.finished = False  # the teacher considers the task done

    def plan(self, t: float) -> None:
        """Append the next segments to ``self.motion`` (called when it is idle)."""
        raise NotImplementedError

    def command(self, t: float) -> np.ndarray:
        guard = 0
        while self.motion.idle(t) and not self.finished and guard < 3:
            self.motion.restart_at(t)
            self.plan(t)
            guard += 1
        return self.motion.command(t)
