"""Reference policies for scoring: the scripted teacher (privileged) and a random policy.

Both implement ``holodex_cli.policy.PolicyLike``, plus the sim-only hook
``attach_sim(world, task, start)`` that the scoring loop calls at the start of every episode:
the teacher uses it to read the object's true state (which a real policy never gets), the
random policy to draw its actions from the episode's own seed.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from holodex_cli.errors import UsageError
from holodex_cli.sim.scene import CAMERAS
from holodex_cli.sim.teacher import sample_params
from holodex_cli.sim.world import JOINT_NAMES

REFERENCE_NAMES = ("teacher", "random")


class TeacherPolicy:
    """The recording teacher run through the scoring loop: targets its own plan 1/rate ahead."""

    def __init__(self, rate_hz: float = 5.0, image_size: int = 128):
        self.cameras = ["cam_1"]  # rendered like a real policy's input, though never looked at
        self.camera_shapes = {"cam_1": (image_size, image_size)}
        self.joint_names = list(JOINT_NAMES)
        self.rate_hz = float(rate_hz)
        self._world = None
        self._teacher = None

    def attach_sim(self, world, task, start) -> None:
        self._world = world
        self._teacher = task.teacher(world, sample_params(start.teacher_rng), start.teacher_rng)

    def reset(self) -> None:
        self._teacher = None

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray) -> np.ndarray:
        if self._teacher is None:
            raise RuntimeError("the teacher reference policy only runs inside the sim")
        target = self._teacher.command(self._world.time + 1.0 / self.rate_hz)
        return target - np.asarray(state, float)

    def explain(self) -> list[dict[str, Any]]:
        return [{"policy": "teacher", "privileged": True}]


class RandomPolicy:
    """Uniform random joint steps of up to ``scale`` rad per control tick."""

    def __init__(self, rate_hz: float = 5.0, scale: float = 0.15, image_size: int = 128):
        self.cameras = ["cam_1"]
        self.camera_shapes = {"cam_1": (image_size, image_size)}
        self.joint_names = list(JOINT_NAMES)
        self.rate_hz = float(rate_hz)
        self.scale = float(scale)
        self._rng = np.random.default_rng(0)

    def attach_sim(self, world, task, start) -> None:
        self._rng = np.random.default_rng(start.sensor_rng.integers(2**63))

    def reset(self) -> None:
        pass

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray) -> np.ndarray:
        return self._rng.uniform(-self.scale, self.scale, size=len(self.joint_names))

    def explain(self) -> list[dict[str, Any]]:
        return [{"policy": "random", "scale": self.scale}]


def reference_policy(name: str, **kwargs: Any):
    if name == "teacher":
        return TeacherPolicy(**kwargs)
    if name == "random":
        return RandomPolicy(**kwargs)
    raise UsageError(f"unknown reference policy {name!r}; use one of {', '.join(REFERENCE_NAMES)} "
                     "or a policy bundle directory")


__all__ = ["CAMERAS", "REFERENCE_NAMES", "RandomPolicy", "TeacherPolicy", "reference_policy"]
