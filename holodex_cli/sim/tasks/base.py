"""What every task provides: its object catalogue, scene bodies, randomisation and success."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from holodex_cli.sim.objects import ObjectSpec
from holodex_cli.sim.scene import PALM_DOWN, RigLayout
from holodex_cli.sim.teacher import REST_POSE, TaskTeacher, TeacherParams


@dataclass(frozen=True)
class EpisodeSetup:
    """The randomised start of an episode (object pose is privileged: never in the state)."""

    object: ObjectSpec
    hand_q: np.ndarray
    object_pose: dict[str, Any]


class Task:
    name: str = ""
    description: str = ""
    time_limit_s: float = 10.0
    catalogue: tuple[ObjectSpec, ...] = ()
    rig: RigLayout = PALM_DOWN  # hand placement and camera poses of this task's scene
    hold_s: float = 0.0  # a goal that must be held: this long (see ``held``)

    def mjcf(self, obj: ObjectSpec) -> tuple[str, str]:
        """(bodies, assets) MJCF fragments for ``obj``."""
        raise NotImplementedError

    def sample_start(self, world, rng: np.random.Generator) -> EpisodeSetup:
        """A random start for ``world`` (built for one object): hand pose and object pose."""
        hand_q = REST_POSE + rng.uniform(-0.04, 0.04, size=REST_POSE.shape)
        return EpisodeSetup(world.object, hand_q,
                            self.sample_object_pose(world, world.object, rng))

    def sample_object_pose(self, world, obj: ObjectSpec, rng: np.random.Generator) -> dict[str, Any]:
        raise NotImplementedError

    def reset(self, world, setup: EpisodeSetup) -> None:
        """Put the hand and the object where ``setup`` says; physics is forwarded."""
        raise NotImplementedError

    def success(self, world) -> bool:
        raise NotImplementedError

    def held(self, world, at_goal: bool) -> bool:
        """Whether the goal has been held for ``hold_s``, given whether it holds now. The hold
        is timed between calls (the scoring loop and the recorder ask every 20 ms) in
        ``world.goal_since``, which ``reset`` sets to None."""
        if not at_goal:
            world.goal_since = None
            return False
        if getattr(world, "goal_since", None) is None:
            world.goal_since = world.time
        return world.time - world.goal_since >= self.hold_s - 1e-9

    def failed(self, world) -> bool:
        """True once the episode can no longer succeed (e.g. the object was dropped)."""
        return False

    def failure(self, world) -> str:
        """Why an episode that did not succeed ended badly, in a few words (for the breakdown
        ``sim eval`` prints): "failed" when ``failed`` says so, else "timed out"."""
        return "failed" if self.failed(world) else "timed out"

    def progress(self, world) -> float:
        """0..1 towards success (for logs and partial credit in reports)."""
        return 1.0 if self.success(world) else 0.0

    def teacher(self, world, params: TeacherParams, rng: np.random.Generator) -> TaskTeacher:
        raise NotImplementedError
