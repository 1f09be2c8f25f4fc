"""The planar-rotation task (palm up, a free object on the palm, turned CCW to a visible goal)."""

import json
import math

import numpy as np
import pytest

from holodex_cli.sim import gl, scene
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.tasks import get_task, task_names
from holodex_cli.sim.tasks.rotate import CATALOGUE, PALM_TOP, RotateTask, couples
from holodex_cli.sim.teacher import sample_params
from holodex_cli.sim.world import JOINT_NAMES
from tests.sim.episode_runs import assert_reproducible, hold, teacher_run
from tests.sim.palm_up import place

mujoco = gl.import_mujoco()


def _episode(seed=3, episode=0, objects=CATALOGUE, size=64):
    task = RotateTask()
    start = start_episode(task, list(objects), seed, episode, size)
    return task, start


def test_registered_with_both_object_splits():
    assert "rotate" in task_names()
    task = get_task("rotate")
    assert task.rig is scene.PALM_UP and task.time_limit_s == 30.0
    splits = [o.split for o in task.catalogue]
    assert splits.count("train") >= 3 and splits.count("unseen") >= 3
    assert len({o.shape for o in task.catalogue}) >= 3
    assert len({o.rgba for o in task.catalogue}) == len(task.catalogue)
    assert len({(o.shape, o.size) for o in task.catalogue}) == len(task.catalogue)


def test_palm_up_rig_leaves_the_default_scene_alone():
    default = scene.scene_xml()
    assert 'pos="0.0 0.0 0.16" xyaxes="0 0 -1 -1 0 0"' in default
    assert scene.scene_xml(rig=scene.PALM_DOWN) == default
    task, start = _episode()
    world = start.world
    palm = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, "palm")
    r = world.data.xmat[palm].reshape(3, 3)
    np.testing.assert_allclose(r[:, 0], [0, 0, 1], atol=1e-9)  # palm normal up
    np.testing.assert_allclose(r[:, 2], [0, 1, 0], atol=1e-9)  # fingers along +y
    for cam in scene.PALM_UP.camera_poses:  # every camera looks down at the palm
        assert cam.pos[2] > PALM_TOP + 0.1 and cam.target[2] < PALM_TOP + 0.02
    world.close()


def test_object_rests_on_the_palm_and_stays_out_of_the_state():
    task, start = _episode(episode=1)
    world = start.world
    assert world.joint_positions().shape == (len(JOINT_NAMES),) == (16,)
    world.step(500)  # 1 s with the hand at rest: the object settles and stays
    assert task.in_hand(world) and not task.failed(world) and not task.success(world)
    assert abs(task.rotation(world)) < math.radians(3)
    world.close()


def test_the_goal_is_a_visible_orientation_reached_from_a_random_start():
    task = RotateTask()
    needed = []
    for episode in range(12):
        _, start = _episode(seed=5, episode=episode)
        world = start.world
        yaw0 = world.rot_start_yaw
        turn = (task.goal_yaw - yaw0) % (2 * math.pi)  # counter-clockwise turn left to the goal
        assert task.turn_range[0] - 1e-9 <= turn <= task.turn_range[1] + 1e-9
        assert math.isclose(world.rot_needed, turn, abs_tol=1e-9)
        needed.append(turn)
        # short of the goal's window: not there, however long it rests
        place(world, task.goal_yaw - task.goal_tol - math.radians(4))
        assert not task.success(world) and 0.5 < task.progress(world) < 1.0
        assert not hold(world, task) and task.failure(world) == "timed out"
        # inside it (the mark near the fingers): a success once it has stayed there
        place(world, task.goal_yaw - task.goal_tol + math.radians(4))
        assert task.at_goal(world) and not task.success(world)  # just arrived
        assert not hold(world, task, task.hold_s - 0.1)
        assert hold(world, task, 0.2)
        world.close()
    assert max(needed) - min(needed) > math.radians(30)  # how far to turn varies per episode


def test_turning_through_the_goal_is_not_a_success():
    task, start = _episode(episode=4)
    world = start.world
    # the mark sweeps through the goal's window without stopping: never held long enough
    for yaw in np.linspace(task.goal_yaw - math.radians(60), task.goal_yaw + math.radians(60), 60):
        place(world, yaw)
        world.step(10)
        assert not task.success(world)
    assert not hold(world, task) and task.failure(world) == "turned past"
    # back in the window (turned clockwise again): the hold starts over, and then counts
    place(world, task.goal_yaw)
    assert not task.success(world)
    assert hold(world, task)
    world.close()


def test_couples_push_counter_clockwise():
    for obj in CATALOGUE:
        for pair in couples(obj):
            for point, normal in pair:
                force = -normal  # a fingertip pushes into the face
                assert point[0] * force[1] - point[1] * force[0] > 0, obj.name


def _teacher_run(seed, episode, seconds=4.0):
    return teacher_run(RotateTask(), CATALOGUE, seed, episode, seconds, size=64)


def test_same_seed_same_start_and_same_teacher_trajectory():
    assert_reproducible(_teacher_run, 7, 2)


def test_object_off_the_palm_is_a_failure_even_when_turned():
    task, start = _episode(episode=3)
    world = start.world
    goal = task.goal_yaw + math.radians(5)  # the mark just past the goal direction
    # turned to the goal and resting on the palm: success
    place(world, goal)
    assert task.in_hand(world) and hold(world, task) and task.progress(world) == 1.0
    # the same turn, but pushed off the palm's free edge: it falls to the table, a failure
    place(world, goal, x=-0.085)
    world.step(400)
    assert float(task.object_position(world)[2]) < PALM_TOP - 0.02  # on its way down / on the table
    assert task.failed(world) and not task.in_hand(world) and not task.success(world)
    assert task.progress(world) == 0.0
    assert task.failure(world) == "dropped"
    # the teacher gives up on a dropped object (the recording ends early)
    teacher = task.teacher(world, sample_params(start.teacher_rng), start.teacher_rng)
    teacher.command(world.time + 5.0)
    assert teacher.finished
    world.close()


def test_tipped_over_object_does_not_count():
    task, start = _episode(episode=0)
    world = start.world
    adr = world.rot_qadr
    yaw = task.goal_yaw + math.radians(5)
    tilt = math.radians(60)  # about x, after the yaw
    qz = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    qx = np.array([math.cos(tilt / 2), math.sin(tilt / 2), 0, 0])
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, qz, qx)
    world.data.qpos[adr:adr + 3] = (0.0, -0.04, PALM_TOP + 0.03)
    world.data.qpos[adr + 3:adr + 7] = quat
    mujoco.mj_forward(world.model, world.data)
    assert task.rotation(world) >= world.rot_needed  # turned far enough, but on its side
    assert not task.in_hand(world) and not task.success(world)
    assert task.failure(world) == "tipped over"  # not dropped: it lies on the palm
    world.close()


def test_an_upright_unfinished_object_timed_out():
    task, start = _episode(episode=1)
    world = start.world
    assert task.in_hand(world) and not task.success(world)
    assert task.failure(world) == "timed out"
    world.close()


def test_recorded_episode_ingests_cleanly(tmp_path):
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.io.ingest import IngestConfig, ingest
    from holodex_cli.sim.recorder import RecordConfig, record

    manifest = record(RecordConfig(task="rotate", episodes=1, seed=4, image_size=32),
                      tmp_path / "rec")
    assert manifest["task"]["name"] == "rotate" and manifest["num_episodes"] == 1
    summary = ingest([tmp_path / "rec"], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert summary["num_episodes"] == 1 and sorted(ds.cameras) == ["cam_1", "cam_2", "cam_3"]
    assert ds.joint_names == JOINT_NAMES and ds.states.shape[1] == 16
    assert ds.images("cam_3").shape[1:] == (32, 32, 3) and ds.depth("cam_1") is not None
    ep = manifest["episodes"][0]
    assert abs(ds.episodes[0].length - ep["duration_s"] * 5) <= 3
    meta = (ds.episodes[0].metadata or {}).get("holodex.sim") or {}
    if meta:
        assert set(json.loads(meta["object_pose"])) == {"x", "y", "yaw"}


@pytest.mark.slow
def test_the_teacher_succeeds_on_the_unseen_objects_too():
    """30 episodes on seed 0, the unseen objects (~1.5 min on 2 cores): the training objects'
    teacher and random bounds are test_references_bounds.py's (50 episodes each), so only the
    unseen half is left here. Measured: teacher 58/60 on all six objects (seed 0) when the task
    was added, 60/60 on seed 1; 30/30 on the unseen ones (seed 0) in 0.3.0."""
    from holodex_cli.sim.evaluate import evaluate

    from tests.sim.verdicts import passes, verdict_decided

    teacher = evaluate("teacher", "rotate", episodes=30, seed=0, objects="unseen",
                       stop=verdict_decided(0.9, 1.0, 30))
    assert passes(teacher.successes, teacher.episodes, 0.9, 1.0, 30), teacher.successes


def test_near_the_goal_the_teacher_shortens_its_strokes_by_how_far_the_last_one_turned():
    task, start = _episode(episode=5)
    world = start.world
    teacher = task.teacher(world, sample_params(start.teacher_rng), start.teacher_rng)
    stroke = math.radians(teacher.params.stroke_deg)
    full = (1.0, 0.7, 0.45, 0.3)
    teacher.remaining = math.radians(150)  # far from the goal: every stroke length
    assert teacher._fractions(full) == list(full)
    teacher.remaining = 0.5 * stroke  # half a stroke left: only strokes ending near the goal
    allowed = teacher._fractions(full)
    assert allowed and all(stroke * f <= teacher.remaining + 0.5 * task.goal_tol for f in allowed)
    assert 1.0 not in allowed
    teacher.gain_ratio = 3.0  # a can that rolls three times as far as the tips sweep
    assert max(teacher._fractions(full)) < max(allowed)
    teacher.remaining = 0.0  # nothing left: still the shortest stroke, never none
    assert teacher._fractions(full) == [0.3]
    world.close()


def test_the_teacher_lets_go_at_the_goal_and_waits_out_the_hold():
    task, start = _episode(episode=6)
    world = start.world
    teacher = task.teacher(world, sample_params(start.teacher_rng), start.teacher_rng)
    place(world, task.goal_yaw)  # as if its last stroke had just ended there
    success_at = None
    while world.time < task.hold_s + 2.0 and not teacher.finished:
        world.set_target(teacher.command(world.time))
        world.step(10)
        if success_at is None and task.success(world):
            success_at = world.time
    assert teacher.strokes == 0  # at the goal: no stroke, only the wait
    assert success_at is not None and success_at >= task.hold_s - 0.05
    assert teacher.finished
    world.close()
