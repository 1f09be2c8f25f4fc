"""Touch's success is a press: a fingertip pushing the spring-loaded button down, and holding."""

import numpy as np
import pytest

from holodex_cli.sim import gl
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.hand_mjcf import TIP_RADIUS
from holodex_cli.sim.kinematics import FingerIK
from holodex_cli.sim.objects import select_objects
from holodex_cli.sim.tasks import get_task
from holodex_cli.sim.tasks import touch

mujoco = gl.import_mujoco()


def _episode(ep=0, seed=7000):
    task = get_task("touch")
    start = start_episode(task, select_objects(task.catalogue, "train", "touch"), seed, ep, 64)
    return task, start


def _hold_tip_at(task, start, dz, seconds):
    """Drive the sampled finger's tip to ``dz`` m above the target's unpressed top and stay."""
    world = start.world
    finger = start.setup.object_pose["sampled_finger"]
    top = touch._top(world.object)
    goal = world.target_centre + np.array([0, 0, top + TIP_RADIUS + dz])
    q, err = FingerIK(world).solve(finger, goal, world.joint_positions())
    assert err < 1e-3
    world.set_target(q)
    successes = []
    for _ in range(int(seconds / 0.02)):
        world.step(10)
        successes.append(task.success(world))
    return successes


def test_a_fingertip_resting_on_the_target_is_not_a_press():
    task, start = _episode()
    with start.world:
        successes = _hold_tip_at(task, start, -0.001, 2.0)  # on the surface, 1 mm in
        assert task.touching(start.world)  # the old rule would have counted this
        assert not any(successes) and task.depth(start.world) < touch.PRESS_DEPTH_M


def test_pushing_the_button_down_and_holding_is_a_press():
    task, start = _episode()
    with start.world as world:
        successes = _hold_tip_at(task, start, -(touch.PRESS_DEPTH_M + touch.PRESS_OVERSHOOT_M), 2.0)
        first = successes.index(True)
        assert first * 0.02 >= touch.HOLD_S  # not before the hold time has passed
        assert task.depth(world) >= touch.PRESS_DEPTH_M
        assert task.tip_force(world) >= touch.PRESS_FORCE_N
        assert task.depth(world) <= touch.TRAVEL_M + 1e-3  # the slider stops at its travel


def test_depth_without_a_fingertip_pushing_does_not_count():
    task, start = _episode()
    with start.world as world:
        world.data.qpos[world.press_qadr] = -0.008  # button held down by nothing
        mujoco.mj_forward(world.model, world.data)
        assert task.depth(world) == pytest.approx(0.008)
        assert task.tip_force(world) == 0.0 and not task.pressing(world)


def test_the_button_springs_back_and_its_pose_is_not_in_the_state():
    task, start = _episode(ep=1)
    with start.world as world:
        assert len(world.joint_positions()) == 16
        world.data.qpos[world.press_qadr] = -0.008
        world.step(250)  # 0.5 s, nothing touching: the spring returns it to the top stop
        assert task.depth(world) < 5e-4
        assert task.progress(world) < 0.6
