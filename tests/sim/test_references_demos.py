"""The demo-driven references, replay and state-nn, on small hand-made datasets."""

from types import SimpleNamespace

import numpy as np
import pytest

from holodex_cli.errors import InputError, UsageError
from holodex_cli.io.dataset import DatasetWriter
from holodex_cli.vinn_core.retrieval import VinnOptions
from holodex_cli.policy import PolicyLike
from holodex_cli.sim.ref_replay import ReplayPolicy
from holodex_cli.sim.ref_state_nn import StateNNPolicy
from holodex_cli.sim.references import REFERENCE_NAMES, open_demos, reference_policy
from holodex_cli.sim.world import JOINT_NAMES

HZ = 5.0
TICK_NS = int(1e9 / HZ)


def _write(path, episodes, *, commands=None, joint_names=JOINT_NAMES, skip=1):
    """A dataset without cameras: ``episodes`` is a list of (n, 16) state arrays."""
    w = DatasetWriter(path, [], joint_names, skip=skip, hz=HZ, has_commands=commands is not None)
    for i, states in enumerate(episodes):
        n = len(states)
        w.begin_episode(f"ep{i}")
        w.append(images={}, states=states, timestamps=10**12 * (i + 1) + TICK_NS * np.arange(n),
                 tick_index=np.arange(n), commands=None if commands is None else commands[i])
        w.end_episode()
    w.close()
    return path


def _axis(j, values):
    """Rows of 16-d states that are zero except joint ``j``."""
    out = np.zeros((len(values), len(JOINT_NAMES)), np.float32)
    out[:, j] = values
    return out


@pytest.fixture
def line_demos(tmp_path):
    """ep0 moves joint 0 through 0, 1, 2, 3; ep1 moves joint 1 through 10, 11."""
    return _write(tmp_path / "ds", [_axis(0, [0, 1, 2, 3]), _axis(1, [10, 11])])


def _state(j, value):
    s = np.zeros(len(JOINT_NAMES))
    s[j] = value
    return s


# -- state-nn ------------------------------------------------------------------------------
def test_state_nn_moves_towards_the_state_k_rows_after_the_nearest(line_demos):
    p = StateNNPolicy(line_demos)
    assert isinstance(p, PolicyLike) and p.cameras == [] and p.rate_hz == HZ
    a = p.act({}, _state(0, 1.1))  # nearest row: ep0 frame 1 (value 1) -> frame 2 (value 2)
    np.testing.assert_allclose(a, _state(0, 0.9), atol=1e-6)
    assert p.explain()[0]["row"] == 1 and p.explain()[0]["next_row"] == 2


def test_state_nn_k_ahead_is_clamped_inside_the_neighbours_own_demo(line_demos):
    p = StateNNPolicy(line_demos, k_ahead=3)
    np.testing.assert_allclose(p.act({}, _state(0, 1.0)), _state(0, 2.0), atol=1e-6)  # 1 -> 3
    p.reset()
    s = _state(1, 10.2)  # nearest: ep1 frame 0; 3 ahead is past ep1's end: clamp to frame 1
    np.testing.assert_allclose(p.act({}, s), _state(1, 11.0) - s, atol=1e-6)
    assert p.explain()[0]["next_row"] == 5  # not a row of another demo


def test_state_nn_uses_the_image_policys_recency_buffer(line_demos):
    p = StateNNPolicy(line_demos)
    assert p.options.k == 1 and p.options.buffer == VinnOptions().buffer and p.options.k_ahead == 1
    s = _state(0, 1.1)
    picks = []
    for _ in range(4):
        p.act({}, s)
        picks.append(p.explain()[0]["row"])
    assert picks[:3] == [1, 2, 0]  # by distance, never re-picking one of the last picks
    assert picks[3] == 3  # then the rest of the table, still the nearest fresh one
    p.reset()
    p.act({}, s)
    assert p.explain()[0]["row"] == 1  # reset clears the buffer


def test_state_nn_moves_towards_the_commanded_target_where_the_demos_have_one(tmp_path):
    # as the image policy's default target: the neighbour is found (and moved on) by measured
    # states, and the action goes to the command of its next row
    states = [_axis(0, [0, 1, 2, 3])]
    ds = _write(tmp_path / "cmd", states, commands=[_axis(0, [0.5, 1.5, 2.5, 3.5])])
    p = StateNNPolicy(ds)
    np.testing.assert_allclose(p.act({}, _state(0, 1.1)), _state(0, 2.5 - 1.1), atol=1e-6)
    assert p.explain()[0]["row"] == 1 and p.explain()[0]["next_row"] == 2


def test_state_nn_takes_the_dataset_skip_as_k(tmp_path):
    ds = _write(tmp_path / "skip2", [_axis(0, [0, 1, 2, 3, 4])], skip=2)
    p = StateNNPolicy(ds)
    np.testing.assert_allclose(p.act({}, _state(0, 1.0)), _state(0, 2.0), atol=1e-6)  # 1 -> 3


# -- replay --------------------------------------------------------------------------------
def _start(seed, index):
    return SimpleNamespace(seed=seed, index=index)


def test_replay_plays_the_commanded_trajectory_open_loop(tmp_path):
    states = [_axis(0, [0, 1, 2, 3]), _axis(0, [5, 5])]
    commands = [_axis(0, [0.5, 1.5, 2.5, 3.5]), _axis(0, [6, 6])]
    p = ReplayPolicy(_write(tmp_path / "cmd", states, commands=commands))
    assert p.source == "commands" and p.cameras == [] and isinstance(p, PolicyLike)
    p.choose(0)
    here = _state(0, 0.2)  # wherever the hand is, the target is the demo's next command
    targets = [p.act({}, here)[0] + 0.2 for _ in range(6)]
    np.testing.assert_allclose(targets, [1.5, 2.5, 3.5, 3.5, 3.5, 3.5], atol=1e-9)
    assert p.explain()[0]["episode"] == "ep0" and p.explain()[0]["source"] == "commands"


def test_replay_falls_back_to_the_measured_states(line_demos):
    p = ReplayPolicy(line_demos)
    assert p.source == "states"
    p.choose(1)
    np.testing.assert_allclose(p.act({}, np.zeros(16)), _state(1, 11.0))
    np.testing.assert_allclose(p.target(0.1), _state(1, 10.5))  # interpolated on timestamps


def test_replay_picks_a_seeded_demo_per_episode(tmp_path):
    demos = _write(tmp_path / "many", [_axis(0, [i, i]) for i in range(8)])
    a, b = ReplayPolicy(demos), ReplayPolicy(demos)
    picks = []
    for ep in range(20):
        a.reset()
        a.attach_sim(None, None, _start(7000, ep))
        picks.append(a.explain()[0]["demo"])
        b.attach_sim(None, None, _start(7000, ep))
        assert b.explain()[0]["demo"] == picks[-1]  # same (seed, episode): same demo
        assert a.act({}, np.zeros(16))[0] == picks[-1]  # and it plays that demo
    assert len(set(picks)) >= 5  # a random demo per episode, not always the same one
    other = [a.episode_demo(7001, ep) for ep in range(20)]
    assert other != picks


# -- bad input -----------------------------------------------------------------------------
def test_all_references_are_policies(line_demos):
    for name in REFERENCE_NAMES:
        if name == "pose-nn":
            continue  # needs sim-recorded demos (object tracks): tests/sim/test_ref_pose_nn.py
        demos = line_demos if name in ("replay", "state-nn") else None
        assert isinstance(reference_policy(name, demos=demos), PolicyLike)


def test_bad_reference_inputs_get_one_clear_line(tmp_path, line_demos):
    with pytest.raises(UsageError, match="unknown reference policy 'oracle'; use one of teacher, "
                       "random, replay, state-nn"):
        reference_policy("oracle")
    for name in ("replay", "state-nn"):
        with pytest.raises(UsageError, match=f"the {name} reference needs the training demos: "
                           "pass `demos` DATASET"):
            reference_policy(name)
    with pytest.raises(UsageError, match="the teacher reference takes no demos"):
        reference_policy("teacher", demos=line_demos)
    with pytest.raises(InputError, match="nope: no such dataset"):
        reference_policy("replay", demos=tmp_path / "nope")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(InputError, match="empty_dir: not a holodex dataset"):
        reference_policy("state-nn", demos=tmp_path / "empty_dir")


def test_demos_whose_joints_are_not_the_rigs_are_refused(tmp_path):
    other = [f"finger_{i}" for i in range(16)]
    bad = _write(tmp_path / "other_hand", [np.zeros((2, 16))], joint_names=other)
    for name in ("replay", "state-nn"):
        with pytest.raises(InputError, match="other_hand: the dataset's 16 joints do not match "
                           "the sim's Allegro hand .*unknown: finger_0"):
            reference_policy(name, demos=bad)
    short = _write(tmp_path / "short", [np.zeros((2, 12))], joint_names=JOINT_NAMES[:12])
    with pytest.raises(InputError, match="short: the dataset's 12 joints .*missing: joint_12.0"):
        StateNNPolicy(short)
    shuffled = _write(tmp_path / "shuffled", [np.zeros((2, 16))], joint_names=JOINT_NAMES[::-1])
    assert open_demos(shuffled).joint_names == JOINT_NAMES[::-1]  # any order: the loop reorders
