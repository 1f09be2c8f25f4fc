"""Helpers for any task's tests: time a hold as the scoring loop does, run the teacher for a
while, check that a run repeats exactly."""

import numpy as np

from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.teacher import sample_params


def hold(world, task, seconds=None) -> bool:
    """Step the physics for ``seconds`` (default: the task's hold time and a tick more),
    asking ``task.success`` every 20 ms as the scoring loop does; whether it succeeded."""
    steps = int(round(((task.hold_s + 0.05) if seconds is None else seconds) / world.timestep))
    for i in range(0, steps, 10):
        world.step(10)
        if task.success(world):
            return True
    return False


def teacher_run(task, objects, seed, episode, seconds, size=32):
    """(sampled start pose, the teacher's commands, the final qpos: hand and object) of a short
    run."""
    start = start_episode(task, list(objects), seed, episode, size)
    world = start.world
    teacher = task.teacher(world, sample_params(start.teacher_rng), start.teacher_rng)
    commands = []
    while world.time < seconds:
        commands.append(world.set_target(teacher.command(world.time)))
        world.step(10)
    pose = world.data.qpos.copy()
    world.close()
    return start.setup.object_pose, np.array(commands), pose


def assert_reproducible(run, seed, episode):
    """``run(seed, episode)`` (a ``teacher_run``) repeats exactly; the next seed starts elsewhere."""
    a, b = run(seed, episode), run(seed, episode)
    assert a[0] == b[0]
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2], b[2])
    assert run(seed + 1, episode)[0] != a[0]
