"""The can-spinning task (palm up, an upright can on the palm, spin it half a turn CCW)."""

import math

import numpy as np

from holodex_cli.sim import scene
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.tasks import get_task, task_names
from holodex_cli.sim.tasks.can_spin import CATALOGUE, CanSpinTask
from tests.sim.episode_runs import assert_reproducible, hold, teacher_run
from tests.sim.palm_up import place


def _episode(seed=3, episode=0, size=32):
    task = CanSpinTask()
    return task, start_episode(task, list(CATALOGUE), seed, episode, size)


def test_registered_with_cans_of_both_splits():
    assert "can-spin" in task_names()
    task = get_task("can-spin")
    assert task.rig is scene.PALM_UP and task.time_limit_s == 30.0
    assert task.turn_range[0] >= math.radians(150) and task.turn_range[1] > math.pi
    assert {o.shape for o in task.catalogue} == {"disc"}
    splits = [o.split for o in task.catalogue]
    assert splits.count("train") >= 3 and splits.count("unseen") >= 3
    assert len({o.size for o in task.catalogue}) == len(task.catalogue)  # radius and height differ
    assert len({o.rgba for o in task.catalogue}) == len(task.catalogue)


def test_more_than_half_a_turn_to_the_goal_then_held_there():
    for episode in range(6):
        task, start = _episode(episode=episode)
        world = start.world
        yaw0, needed = world.rot_start_yaw, world.rot_needed
        assert task.turn_range[0] - 1e-9 <= needed <= task.turn_range[1] + 1e-9
        # turned in steps, as the scoring loop sees it (it checks every 20 ms)
        for turned in np.linspace(0.0, needed - task.goal_tol - math.radians(2), 8):
            place(world, yaw0 + turned)
            assert math.isclose(task.rotation(world), turned, abs_tol=1e-6)
            assert not task.success(world)
        place(world, yaw0 + needed + math.radians(1))
        # the turn is counted unwrapped (past half a turn it would read negative wrapped) ...
        assert task.rotation(world) > math.pi * 0.8 and task.progress(world) == 1.0
        # ... and the goal is the mark's direction, kept for the hold time
        assert task.at_goal(world) and not task.success(world) and hold(world, task)
        # turning back clockwise takes the count back down
        for turned in (needed - math.radians(60), math.radians(20)):
            place(world, yaw0 + turned)
            task.rotation(world)
        assert math.isclose(task.rotation(world), math.radians(20), abs_tol=1e-6)
        world.close()


def test_a_new_episode_starts_counting_from_zero():
    task, start = _episode(episode=2)
    world = start.world
    place(world, world.rot_start_yaw + math.radians(120))
    task.rotation(world)
    task.reset(world, start.setup)
    assert abs(task.rotation(world)) < 1e-6
    world.close()


def test_can_off_the_palm_is_a_failure():
    task, start = _episode(episode=3)
    world = start.world
    place(world, world.rot_start_yaw, x=-0.085)
    world.step(400)
    assert task.failed(world) and not task.success(world) and task.progress(world) == 0.0
    world.close()


def _teacher_run(seed, episode, seconds=3.0):
    return teacher_run(CanSpinTask(), CATALOGUE, seed, episode, seconds)


def test_same_seed_same_start_and_same_teacher_trajectory():
    assert_reproducible(_teacher_run, 11, 0)
