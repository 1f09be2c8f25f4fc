"""Seeded episode starts shared by recording and scoring.

Episode ``i`` of a run with seed ``s`` draws everything from ``SeedSequence([s, i])`` (split
into independent streams for the start, the teacher and the sensors), so it is the same
episode whatever the number of episodes around it. Objects are taken in turn from the
selection, so every object gets its share. A varied scene (``sim.variation``) is drawn from a
fourth stream of its own, keyed by the run's purpose (record | eval).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from holodex_cli.sim.objects import ObjectSpec
from holodex_cli.sim.scene import PALM_DOWN
from holodex_cli.sim.tasks import EpisodeSetup, Task
from holodex_cli.sim.variation import SceneVariation, check_scene, draw_variation
from holodex_cli.sim.world import SimWorld


@dataclass
class EpisodeStart:
    index: int
    seed: int
    world: SimWorld
    setup: EpisodeSetup
    teacher_rng: np.random.Generator
    sensor_rng: np.random.Generator
    variation: SceneVariation | None = None  # None: the clean scene


def episode_rngs(seed: int, episode: int) -> list[np.random.Generator]:
    """Three independent generators: start state, teacher, sensors."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), int(episode)]).spawn(3)]


def start_episode(task: Task, objects: Sequence[ObjectSpec], seed: int, episode: int,
                  max_image_size: int, scene: str = "clean",
                  purpose: str = "record") -> EpisodeStart:
    """Build the world for episode ``episode`` and put it in its randomised start state.

    ``scene`` "varied" draws the episode's scene (``sim.variation``) from the ``purpose``'s own
    stream (record | eval), apart from the start, teacher and sensor streams: the start state
    and the physics are the clean scene's episode."""
    setup_rng, teacher_rng, sensor_rng = episode_rngs(seed, episode)
    obj = objects[episode % len(objects)]
    variation = None
    if check_scene(scene) == "varied":
        variation = draw_variation(getattr(task, "rig", PALM_DOWN), seed, episode, purpose,
                                   unseen=obj.split == "unseen")
    world = SimWorld(task, obj, max_image_size=max_image_size, variation=variation)
    setup = task.sample_start(world, setup_rng)
    task.reset(world, setup)
    return EpisodeStart(episode, seed, world, setup, teacher_rng, sensor_rng, variation)
