"""Seeded episode starts shared by recording and scoring.

Episode ``i`` of a run with seed ``s`` draws everything from ``SeedSequence([s, i])`` (split
into independent streams for the start, the teacher and the sensors), so it is the same
episode whatever the number of episodes around it. Objects are taken in turn from the
selection, so every object gets its share.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from holodex_cli.sim.objects import ObjectSpec
from holodex_cli.sim.tasks import EpisodeSetup, Task
from holodex_cli.sim.world import SimWorld


@dataclass
class EpisodeStart:
    index: int
    seed: int
    world: SimWorld
    setup: EpisodeSetup
    teacher_rng: np.random.Generator
    sensor_rng: np.random.Generator


def episode_rngs(seed: int, episode: int) -> list[np.random.Generator]:
    """Three independent generators: start state, teacher, sensors."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), int(episode)]).spawn(3)]


def start_episode(task: Task, objects: Sequence[ObjectSpec], seed: int, episode: int,
                  max_image_size: int) -> EpisodeStart:
    """Build the world for episode ``episode`` and put it in its randomised start state."""
    setup_rng, teacher_rng, sensor_rng = episode_rngs(seed, episode)
    obj = objects[episode % len(objects)]
    world = SimWorld(task, obj, max_image_size=max_image_size)
    setup = task.sample_start(world, setup_rng)
    task.reset(world, setup)
    return EpisodeStart(episode, seed, world, setup, teacher_rng, sensor_rng)
