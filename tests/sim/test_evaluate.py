import json

import numpy as np
import pytest

from holodex_cli.artifacts import to_jsonable
from holodex_cli.errors import UsageError
from holodex_cli.policy import PolicyLike
from holodex_cli.sim.evaluate import EpisodeOutcome, evaluate, failure_counts, wilson_interval
from holodex_cli.sim.references import RandomPolicy, TeacherPolicy, reference_policy
from holodex_cli.sim.world import JOINT_NAMES


class ScriptedPolicy:
    """A minimal in-memory PolicyLike: holds still, remembers what it was given."""

    def __init__(self, cameras=("cam_1",), shapes=None, joint_names=JOINT_NAMES, action_size=None):
        self.cameras = list(cameras)
        self.camera_shapes = shapes or {c: (24, 32) for c in cameras}
        self.joint_names = list(joint_names)
        self.rate_hz = 5.0
        self.action_size = action_size or len(self.joint_names)
        self.seen = []
        self.resets = 0

    def act(self, images, state):
        self.seen.append(({c: (im.shape, im.dtype) for c, im in images.items()}, state.copy()))
        return np.zeros(self.action_size)

    def reset(self):
        self.resets += 1

    def explain(self):
        return []


def test_wilson_interval_known_values():
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_references_are_policies():
    for name in ("teacher", "random"):
        assert isinstance(reference_policy(name), PolicyLike)
        assert evaluate(name, "touch", episodes=1, seed=2).policy == name  # named as asked
    with pytest.raises(UsageError, match="unknown reference policy 'oracle'"):
        reference_policy("oracle")


def test_loop_renders_the_policys_cameras_in_its_joint_order():
    policy = ScriptedPolicy(cameras=("cam_2", "cam_3"), shapes={"cam_2": (40, 56), "cam_3": (20, 20)},
                            joint_names=JOINT_NAMES[::-1])
    result = evaluate(policy, "touch", episodes=2, seed=3)
    assert policy.resets == 2 and result.episodes == 2
    assert all(o.policy_steps == 50 and not o.success for o in result.outcomes)  # 10 s at 5 Hz
    # a hand that holds still never presses the button: both episodes ran out of time
    assert [o.failure for o in result.outcomes] == ["timed out", "timed out"]
    assert result.failures == {"timed out": 2}
    images, state = policy.seen[0]
    assert images == {"cam_2": ((40, 56, 3), np.uint8), "cam_3": ((20, 20, 3), np.uint8)}
    assert state.shape == (16,) and 0.3 < state[3] < 0.6  # joint_12.0 (thumb base) is 4th
    assert result.success_rate == 0 and result.ci95[0] == 0.0
    json.dumps(to_jsonable(result.to_dict()))


def test_teacher_scores_high_through_the_loop():
    result = evaluate(TeacherPolicy(), "touch", episodes=8, seed=1000)
    assert result.success_rate >= 0.9
    assert result.time_to_success_s["mean"] < 10.0
    assert all(o.time_to_success_s is not None for o in result.outcomes if o.success)
    assert all((o.failure is None) == o.success for o in result.outcomes)
    assert sum(result.failures.values()) == result.episodes - result.successes


@pytest.mark.slow
def test_teacher_high_and_random_near_zero_on_both_tasks():
    spin = evaluate("teacher", "spin", episodes=4, seed=1000, objects="unseen")
    assert spin.success_rate >= 0.75  # all four here; >= 90% over larger sets (see test_teacher)
    for task, n in (("touch", 10), ("spin", 4)):
        random = evaluate(RandomPolicy(), task, episodes=n, seed=1000)
        assert random.success_rate <= 0.2, (task, random.successes)


def test_failure_counts_most_common_first():
    def outcome(i, success, failure):
        return EpisodeOutcome(i, "cube", success, 1.0 if success else None, 1.0, 5, 1.0, failure)

    outcomes = [outcome(0, True, None), outcome(1, False, "dropped"), outcome(2, False, "tipped over"),
                outcome(3, False, "tipped over"), outcome(4, False, "timed out")]
    assert list(failure_counts(outcomes).items()) == [("tipped over", 2), ("dropped", 1), ("timed out", 1)]
    assert failure_counts(outcomes[:1]) == {}


def test_same_seed_same_result():
    a = evaluate("random", "touch", episodes=2, seed=5)
    b = evaluate("random", "touch", episodes=2, seed=5)
    assert [o.progress for o in a.outcomes] == [o.progress for o in b.outcomes]


def test_a_stopped_run_holds_the_full_runs_first_episodes():
    full = evaluate("teacher", "touch", episodes=3, seed=5)
    asked = []

    def stop(outcomes):
        asked.append(len(outcomes))
        return len(outcomes) == 2

    early = evaluate("teacher", "touch", episodes=3, seed=5, stop=stop)
    assert asked == [1, 2]  # asked after each episode but the last
    assert early.episodes == 2 and early.outcomes == full.outcomes[:2]
    assert early.successes == sum(o.success for o in full.outcomes[:2])
    assert early.success_rate == early.successes / 2
    never = evaluate("teacher", "touch", episodes=3, seed=5, stop=lambda o: False)
    assert never.outcomes == full.outcomes


def test_bad_policies_get_clear_errors():
    with pytest.raises(UsageError, match="needs camera\\(s\\) cam_9 that the sim does not have"):
        evaluate(ScriptedPolicy(cameras=("cam_9",)), "touch", episodes=1)
    with pytest.raises(UsageError, match="state has 12 joints, the sim's Allegro hand has 16"):
        evaluate(ScriptedPolicy(joint_names=JOINT_NAMES[:12]), "touch", episodes=1)
    wrong = JOINT_NAMES[:15] + ["thumb_tip"]
    with pytest.raises(UsageError, match="joint names do not match.*thumb_tip"):
        evaluate(ScriptedPolicy(joint_names=wrong), "touch", episodes=1)
    with pytest.raises(UsageError, match="action of shape \\(3,\\).*expects \\(16,\\)"):
        evaluate(ScriptedPolicy(action_size=3), "touch", episodes=1)
    with pytest.raises(UsageError, match="image size for cam_1 is \\(4, 4\\)"):
        evaluate(ScriptedPolicy(shapes={"cam_1": (4, 4)}), "touch", episodes=1)
    with pytest.raises(UsageError, match="unknown task 'fold'"):
        evaluate(ScriptedPolicy(), "fold", episodes=1)
    with pytest.raises(UsageError, match="has no object 'mug'"):
        evaluate(ScriptedPolicy(), "spin", episodes=1, objects="mug")
    with pytest.raises(UsageError, match="lacks cameras"):
        evaluate(object(), "touch", episodes=1)


def test_video_is_a_grid_of_the_rollouts(tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    out = tmp_path / "rollouts.mp4"
    result = evaluate("teacher", "touch", episodes=2, seed=1, video=out)
    assert result.video == str(out) and out.stat().st_size > 1000
    reader = imageio.get_reader(out)
    frame = reader.get_data(0)
    assert frame.shape == (128, 256, 3)  # two 128 px tiles side by side
    assert reader.count_frames() >= 10
    with pytest.raises(UsageError, match="`video` must name an .mp4"):
        evaluate("teacher", "touch", episodes=1, video=tmp_path / "x.gif")


def test_ramp_moves_the_target_linearly_over_each_tick(monkeypatch):
    from holodex_cli.sim.world import JOINT_LIMITS, SimWorld

    class Step(ScriptedPolicy):
        def act(self, images, state):
            return np.full(len(state), 0.05)  # a step of 0.05 rad on every joint

    calls = []
    original, original_put = SimWorld.set_target, SimWorld.put_target

    def spy(self, q):
        calls.append(np.asarray(q, float).copy())
        return original(self, q)

    def spy_put(self, q):  # the ramp's per-step writes
        calls.append(np.asarray(q, float).copy())
        original_put(self, q)
        np.testing.assert_array_equal(self.target(), q)

    monkeypatch.setattr(SimWorld, "set_target", spy)
    monkeypatch.setattr(SimWorld, "put_target", spy_put)
    stepped = evaluate(Step(), "touch", episodes=1, seed=3, ramp=False)
    n_stepped = len(calls)
    calls.clear()
    ramped = evaluate(Step(), "touch", episodes=1, seed=3)  # the default
    assert (stepped.control, ramped.control) == ("step", "ramp")
    ticks = ramped.outcomes[0].policy_steps
    assert n_stepped == stepped.outcomes[0].policy_steps  # one target per tick
    per_tick = (len(calls) - ticks) // ticks
    assert per_tick >= 10 and len(calls) == ticks * (per_tick + 1)
    # tick 2: the new target, then per_tick targets from the previous one towards it
    new, ramp = calls[per_tick + 1], calls[per_tick + 2:2 * per_tick + 2]
    previous = np.clip(calls[per_tick], JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
    target = np.clip(new, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
    np.testing.assert_allclose(ramp[per_tick // 2 - 1], previous + 0.5 * (target - previous), atol=1e-9)
    np.testing.assert_allclose(ramp[-1], target, atol=1e-12)


def test_the_ramp_rows_are_the_per_step_interpolation_bit_for_bit():
    from holodex_cli.sim.world import JOINT_LIMITS, SimWorld

    rng = np.random.default_rng(0)
    lo, hi = JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]
    start = rng.uniform(lo, hi)
    end = np.clip(start + rng.normal(0, 0.5, len(start)), lo, hi)
    end[:3] = hi[:3]  # at the limit: the clip keeps rounding from stepping past it
    path = SimWorld.target_ramp(start, end, 25)
    for i in range(25):  # what the loop computed per physics step before
        np.testing.assert_array_equal(path[i], np.clip(start + (i + 1) / 25 * (end - start), lo, hi))
    np.testing.assert_array_equal(path[-1], end)
