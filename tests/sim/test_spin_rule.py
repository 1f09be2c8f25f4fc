"""Spin's rule: turn the handle to its post (either way, the colour of the post and of the
spindle's stem saying which) and hold it there; turning far the wrong way fails the episode."""

import math
from dataclasses import replace

import numpy as np
import pytest

from holodex_cli.sim import gl
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.tasks.spin import (GOAL_RANGE_DEG, GOAL_TOL_RAD, HOLD_S, POST_GAP, POST_RGBA,
                                        WRONG_WAY_RAD, SpinTask)
from holodex_cli.sim.teacher import sample_params
from tests.sim.episode_runs import assert_reproducible, hold, teacher_run

mujoco = gl.import_mujoco()
TASK = SpinTask()


def _world(goal_offset_deg: float, seed: int = 5):
    start = start_episode(TASK, list(TASK.catalogue[:1]), seed, 0, 32)
    pose = dict(start.setup.object_pose)
    pose["goal"] = pose["angle"] + math.radians(goal_offset_deg)
    setup = replace(start.setup, object_pose=pose)
    TASK.reset(start.world, setup)
    return start.world, pose


def _turn_to(world, angle: float) -> None:
    world.data.qpos[world.spin_qadr] = angle
    world.data.qvel[:] = 0
    mujoco.mj_forward(world.model, world.data)


def test_starts_put_the_post_either_way_within_the_range():
    offsets = []
    for episode in range(80):
        start = start_episode(TASK, list(TASK.catalogue), 11, episode, 32)
        p = start.setup.object_pose
        offsets.append(math.degrees(p["goal"] - p["angle"]))
        start.world.close()
    mags = np.abs(offsets)
    assert mags.min() >= GOAL_RANGE_DEG[0] and mags.max() <= GOAL_RANGE_DEG[1]
    ways = np.sign(offsets)
    assert 25 <= (ways > 0).sum() <= 55  # both ways, about half each


@pytest.mark.parametrize("offset", [100.0, -100.0])
def test_post_stands_at_the_goal_coloured_by_the_way_to_turn(offset):
    world, pose = _world(offset)
    m, d = world.model, world.data
    post = d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "goal_post")]
    r = world.object.size[0] + POST_GAP
    expected = (pose["x"] + r * math.cos(pose["goal"]), pose["y"] + r * math.sin(pose["goal"]))
    np.testing.assert_allclose(post[:2], expected, atol=1e-6)
    assert post[2] < 0.072  # below the spokes: the handle turns over it
    for geom in ("goal_post", "spin_post"):  # the post and the stem say which way
        rgba = m.geom_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, geom)]
        np.testing.assert_allclose(rgba, POST_RGBA[1.0 if offset > 0 else -1.0])
    assert TASK.object_pose(world)["goal"] == pytest.approx(pose["goal"])
    world.close()


def test_success_needs_the_handle_held_at_the_post():
    world, pose = _world(100.0)
    assert not TASK.success(world) and TASK.progress(world) == 0.0
    _turn_to(world, pose["goal"] - 0.5 * GOAL_TOL_RAD)
    assert not hold(world, TASK, HOLD_S - 0.2)  # at the post, not yet long enough
    _turn_to(world, pose["goal"] + 2 * GOAL_TOL_RAD)  # through it: the hold starts again
    assert not TASK.success(world)
    assert TASK.failure(world) == "turned past"
    _turn_to(world, pose["goal"] + 0.5 * GOAL_TOL_RAD)
    assert hold(world, TASK)
    world.close()


@pytest.mark.parametrize("offset", [90.0, -90.0])
def test_turning_far_the_wrong_way_fails(offset):
    world, pose = _world(offset)
    away = -math.copysign(1.0, offset)
    _turn_to(world, pose["angle"] + away * (WRONG_WAY_RAD - 0.05))
    assert not TASK.failed(world) and TASK.failure(world) == "timed out"
    _turn_to(world, pose["angle"] + away * (WRONG_WAY_RAD + 0.05))
    assert TASK.failed(world) and TASK.failure(world) == "wrong way"
    _turn_to(world, pose["angle"] + 0.5 * math.radians(offset))  # half way there
    assert TASK.progress(world) == pytest.approx(0.5, abs=1e-6)
    world.close()


def test_teacher_turns_either_way_to_the_post_and_holds_it():
    seen = set()
    for episode in range(6):
        start = start_episode(TASK, list(TASK.catalogue[:3]), 4242, episode, 32)
        world = start.world
        p = start.setup.object_pose
        teacher = TASK.teacher(world, sample_params(start.teacher_rng), start.teacher_rng)
        ok = False
        while world.time < TASK.time_limit_s and not ok:
            world.set_target(teacher.command(world.time))
            world.step(10)
            ok = TASK.success(world)
        assert ok, (episode, p)
        assert abs(TASK.goal_error(world)) <= GOAL_TOL_RAD
        seen.add(p["goal"] > p["angle"])
        world.close()
    assert seen == {True, False}


def test_episodes_are_reproducible():
    def run(seed, episode):
        return teacher_run(TASK, TASK.catalogue, seed, episode, 4.0)

    assert_reproducible(run, 77, 1)
    pose, _, qpos = run(77, 1)
    world, _ = _world(100.0)  # every spin world has the same joints
    hinge = world.spin_qadr
    world.close()
    assert abs(qpos[hinge] - pose["angle"]) > math.radians(5)  # the teacher turned it within 4 s
