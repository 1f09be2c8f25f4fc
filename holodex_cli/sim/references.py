"""Reference policies for scoring: the yardstick every learned policy is read against.

- ``teacher``: the scripted teacher (privileged: it reads the object's true state). The ceiling.
- ``random``: uniform random joint steps. The floor.
- ``replay``: a training demo's commanded trajectory played back open loop, blind
  (``sim.ref_replay``). It shows whether a task needs to look at all.
- ``state-nn``: VINN with the image embedding replaced by the joint state (``sim.ref_state_nn``).
  It shows whether images add anything over proprioception.
- ``pose-nn``: VINN with a perfect encoder: retrieval by the object's true pose and the joint
  state (privileged, ``sim.ref_pose_nn``). The ceiling of nearest-neighbour retrieval on the
  demos: it tells an encoder problem from a demo / action-rule problem.

All implement ``holodex_cli.policy.PolicyLike``, plus the sim-only hook
``attach_sim(world, task, start)`` that the scoring loop calls at the start of every episode:
the teacher uses it to read the object's true state (which a real policy never gets), the
random and replay references to draw from the episode's own seed. ``replay``, ``state-nn``
and ``pose-nn`` need the training demos: an ingested dataset (``open_demos``) whose joints are the rig's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from holodex_cli.errors import InputError, UsageError
from holodex_cli.sim.scene import CAMERAS
from holodex_cli.sim.teacher import sample_params
from holodex_cli.sim.world import JOINT_NAMES

REFERENCE_NAMES = ("teacher", "random", "replay", "state-nn", "pose-nn")
DEMO_REFERENCES = ("replay", "state-nn", "pose-nn")  # the ones that need --demos


class TeacherPolicy:
    """The recording teacher run through the scoring loop: targets its own plan 1/rate ahead."""

    name = "teacher"

    def __init__(self, rate_hz: float = 5.0):
        # blind: the loop renders nothing for it (rendering a frame it never looked at took a
        # third of an episode's time)
        self.cameras: list[str] = []
        self.camera_shapes: dict[str, tuple[int, int]] = {}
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

    name = "random"

    def __init__(self, rate_hz: float = 5.0, scale: float = 0.15):
        self.cameras: list[str] = []  # blind, as the teacher
        self.camera_shapes: dict[str, tuple[int, int]] = {}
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


def open_demos(demos):
    """The training demos for ``replay`` / ``state-nn`` / ``pose-nn``: a ``Dataset`` or a dataset directory.

    Raises InputError (naming the dataset) when it cannot be opened, holds no frames, or its
    joints are not the rig's 16 Allegro joints (any order is fine: the loop reorders).
    """
    from holodex_cli.io.dataset import Dataset

    if isinstance(demos, Dataset):
        ds = demos
    else:
        path = Path(demos)
        if not path.exists():
            raise InputError("no such dataset; give `demos` a dataset that holodex ingest "
                             "wrote", path=path)
        if not path.is_dir() or not (path / "manifest.json").is_file():
            raise InputError("not a holodex dataset (no manifest.json); give `demos` the "
                             "output directory of holodex ingest", path=path)
        ds = Dataset.open(path)
    names = list(ds.joint_names)
    if len(names) != len(JOINT_NAMES) or set(names) != set(JOINT_NAMES):
        extra = [n for n in names if n not in JOINT_NAMES]
        missing = [n for n in JOINT_NAMES if n not in names]
        detail = "; ".join(p for p in (f"unknown: {', '.join(extra[:4])}" if extra else "",
                                       f"missing: {', '.join(missing[:4])}" if missing else "",
                                       "" if extra or missing else "repeated names") if p)
        raise InputError(f"the dataset's {len(names)} joints do not match the sim's Allegro hand "
                         f"({len(JOINT_NAMES)} joints {JOINT_NAMES[0]} .. {JOINT_NAMES[-1]}; "
                         f"{detail}); record the demos with this rig", path=ds.path)
    if ds.num_frames == 0 or not ds.episodes:
        raise InputError("the dataset holds no frames; re-run ingest on the demos", path=ds.path)
    return ds


def demo_targets(ds, options) -> np.ndarray:
    """What the demo-retrieving references move towards, as the image policy does
    (``VinnOptions.target``): the commanded joint targets where the dataset has them."""
    source = options.target_source(ds.commands is not None)
    return np.asarray(ds.commands if source == "command" else ds.states, dtype=np.float64)


def reference_policy(name: str, *, demos=None, **kwargs: Any):
    """The reference called ``name``; the ``DEMO_REFERENCES`` need ``demos`` (a dataset)."""
    if name not in REFERENCE_NAMES:
        raise UsageError(f"unknown reference policy {name!r}; use one of "
                         f"{', '.join(REFERENCE_NAMES)} or a policy bundle directory")
    if name in DEMO_REFERENCES:
        if demos is None:
            raise UsageError(f"the {name} reference needs the training demos: pass `demos` "
                             "DATASET (an ingested holodex dataset)")
        ds = open_demos(demos)
        if name == "replay":
            from holodex_cli.sim.ref_replay import ReplayPolicy

            return ReplayPolicy(ds, **kwargs)
        if name == "pose-nn":
            from holodex_cli.sim.ref_pose_nn import PoseNNPolicy

            return PoseNNPolicy(ds, **kwargs)
        from holodex_cli.sim.ref_state_nn import StateNNPolicy

        return StateNNPolicy(ds, **kwargs)
    if demos is not None:
        raise UsageError(f"the {name} reference takes no demos; `demos` is for "
                         f"{', '.join(DEMO_REFERENCES)}")
    return TeacherPolicy(**kwargs) if name == "teacher" else RandomPolicy(**kwargs)


__all__ = ["CAMERAS", "DEMO_REFERENCES", "REFERENCE_NAMES", "RandomPolicy", "TeacherPolicy",
           "demo_targets", "open_demos", "reference_policy"]
