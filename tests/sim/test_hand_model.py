import numpy as np
import pytest

from holodex_cli.sim import hand_mjcf, scene
from holodex_cli.sim.tasks import get_task
from holodex_cli.sim.world import JOINT_NAMES, SimWorld, mujoco

FINGER = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
THUMB = [(0.263, 1.396), (-0.105, 2.0), (-0.189, 1.644), (-0.162, 1.719)]


@pytest.fixture(scope="module")
def world():
    task = get_task("touch")
    w = SimWorld(task, task.catalogue[0], max_image_size=32)
    target = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_BODY, "target")
    w.model.body_pos[target] = (0.5, 0.5, 0.5)  # out of the fingers' way: free motion only
    yield w
    w.close()


def test_joint_names_and_limits_are_the_allegro_right_hands(world):
    m = world.model
    assert JOINT_NAMES == [f"joint_{i}.0" for i in range(16)]
    expected = np.array(FINGER * 3 + THUMB)
    for i, name in enumerate(JOINT_NAMES):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert m.jnt_limited[j]
        np.testing.assert_allclose(m.jnt_range[j], expected[i])
        a = world.actuator_ids[i]
        assert m.actuator_trnid[a, 0] == j
        np.testing.assert_allclose(m.actuator_ctrlrange[a], expected[i])
    np.testing.assert_allclose(hand_mjcf.JOINT_LIMITS, expected)


def test_position_control_runs_at_least_100_hz_and_the_wrist_is_fixed(world):
    m = world.model
    assert 1.0 / m.opt.timestep >= 100
    assert m.nu == 16
    assert all(m.actuator_gainprm[a, 0] > 0 and m.actuator_biasprm[a, 1] == -m.actuator_gainprm[a, 0]
               for a in world.actuator_ids)  # position servo: force = kp (ctrl - q)
    palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "palm")
    assert m.body_parentid[palm] == 0 and m.body_jntnum[palm] == 0


def test_three_named_cameras():
    xml = scene.scene_xml()
    assert [c.name for c in scene.CAMERA_POSES] == ["cam_1", "cam_2", "cam_3"]
    for cam in scene.CAMERAS:
        assert f'name="{cam}"' in xml


def test_fingers_follow_a_position_target(world):
    world.reset(np.clip(np.zeros(16), hand_mjcf.JOINT_LIMITS[:, 0], hand_mjcf.JOINT_LIMITS[:, 1]))
    target = hand_mjcf.JOINT_LIMITS.mean(axis=1)
    world.set_target(target)
    world.step(int(1.0 / world.timestep))  # 1 s
    assert np.abs(world.joint_positions() - target).max() < 0.05


def test_targets_beyond_the_limits_are_clipped_and_joints_stay_within(world):
    rng = np.random.default_rng(0)
    lo, hi = hand_mjcf.JOINT_LIMITS.T
    world.reset((lo + hi) / 2)
    worst = 0.0
    for _ in range(40):
        wild = rng.choice([-5.0, 5.0], size=16)
        set_ = world.set_target(wild)
        assert np.all(set_ >= lo) and np.all(set_ <= hi)
        for _ in range(50):
            world.step(1)
            q = world.joint_positions()
            worst = max(worst, float(np.max(np.maximum(lo - q, q - hi))))
    assert worst < 0.02  # soft limits: bang-bang targets overshoot by at most ~0.01 rad


def test_state_is_the_hand_joints_only():
    task = get_task("spin")
    with SimWorld(task, task.catalogue[0], max_image_size=32) as w:
        task.reset(w, task.sample_start(w, np.random.default_rng(0)))
        before = w.joint_positions()
        assert w.model.nq == 17 and before.shape == (16,)  # the spinner's hinge is not state
        w.data.qpos[w.spin_qadr] += 1.0  # turning the object leaves the robot state unchanged
        np.testing.assert_array_equal(w.joint_positions(), before)
