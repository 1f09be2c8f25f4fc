import numpy as np
import pytest

from holodex_cli.vinn_core.metrics import (ActionScale, mean_action_mse, one_second_frames,
                                           random_pick_mse, retrieval_action_error, vinn_offline,
                                           zscored_mse)


def _toy():
    # two training episodes (rows 0-2 and 3-5), one held-out episode (rows 6-7); 1-d states
    states = np.array([[0.0], [1.0], [2.0], [10.0], [12.0], [14.0], [0.1], [1.1]], np.float32)
    next_index = np.array([1, 2, 2, 4, 5, 5, 7, 7])
    # embeddings: held-out row 6 is nearest to row 0, row 7 nearest to row 4
    emb = np.array([[0.0], [5.0], [9.0], [20.0], [30.0], [40.0], [0.1], [29.0]], np.float32)
    return states, next_index, emb


def test_vinn_offline_against_a_hand_computed_example():
    states, nxt, emb = _toy()
    scale = ActionScale(std=np.array([2.0]))
    db, q = np.arange(6), np.array([6, 7])
    ev = vinn_offline(emb, db, q, states, nxt, [1, 2], scale, weighting="uniform", mode="relative")
    # k=1: row 6 -> row 0 (action 1.0), row 7 -> row 4 (action 2.0); targets 1.0 and 0.0
    assert ev.mse[1] == pytest.approx(((1.0 - 1.0) ** 2 + (2.0 - 0.0) ** 2) / 2 / 4)
    # k=2 uniform: row 6 -> rows 0, 1 (actions 1, 1); row 7 -> rows 4, 5 or 3 (d=1 each)
    assert ev.neighbours[0].tolist() == [0, 1] and ev.neighbours[1, 0] == 4
    np.testing.assert_allclose(ev.distances[0], [0.1, 4.9], rtol=1e-5)
    cur = vinn_offline(emb, db, q, states, nxt, [1], scale, weighting="nearest", mode="current")
    # current mode: s[t*+k] - s_t = s[1] - s[6] = 0.9 ; s[5] - s[7] = 12.9
    assert cur.mse[1] == pytest.approx(((0.9 - 1.0) ** 2 + (12.9 - 0.0) ** 2) / 2 / 4, rel=1e-5)


def test_k_larger_than_the_database_uses_what_exists():
    states, nxt, emb = _toy()
    scale = ActionScale(std=np.array([1.0]))
    ev = vinn_offline(emb, np.arange(3), np.array([6]), states, nxt, [1, 5], scale, mode="relative")
    assert (ev.neighbours[0, 3:] == -1).all() and np.isinf(ev.distances[0, 3:]).all()
    assert np.isfinite(ev.mse[5])


def test_mean_action_predictor_and_scale():
    rng = np.random.default_rng(0)
    actions = rng.normal(3.0, 2.0, size=(5000, 3))
    scale = ActionScale.from_actions(actions)
    np.testing.assert_allclose(scale.std, 2.0, rtol=0.05)
    held_out = rng.normal(3.0, 2.0, size=(5000, 3))
    assert mean_action_mse(actions, held_out, scale) == pytest.approx(1.0, abs=0.06)
    assert zscored_mse(held_out, held_out, scale) == 0.0
    assert ActionScale.from_actions(np.zeros((4, 2))).std.tolist() == [1.0, 1.0]  # constant joints


def test_random_pick_is_the_mean_action_plus_the_actions_own_variance():
    rng = np.random.default_rng(1)
    train = rng.normal(0.5, 2.0, size=(400, 2))
    target = rng.normal(0.5, 2.0, size=(300, 2))
    scale = ActionScale.from_actions(train)
    # the exact expectation over picks equals the average over every database frame as the pick
    every = np.mean([zscored_mse(np.broadcast_to(a, target.shape), target, scale) for a in train])
    assert random_pick_mse(train, target, scale) == pytest.approx(every, rel=1e-9)
    assert random_pick_mse(train, target, scale) == pytest.approx(
        mean_action_mse(train, target, scale) + 1.0, rel=1e-9)
    assert one_second_frames(5.0) == 5 and one_second_frames(0.2) == 1


def test_retrieval_action_error_against_a_hand_computed_example():
    # one episode of 1-d states 0, 1, 3, 6 (rows 0-3) as the database, a held-out one (rows 4-6)
    states = np.array([[0.0], [1.0], [3.0], [6.0], [0.0], [2.0], [2.0]])
    nxt1 = np.array([1, 2, 3, 3, 5, 6, 6])
    nxt2 = np.array([2, 3, 3, 3, 6, 6, 6])
    db, q = np.arange(4), np.array([4, 5, 6])
    nb = np.array([0, 1, 3])  # each held-out frame's nearest database frame
    one = retrieval_action_error(nb, q, db, states, nxt1)
    train = np.array([1.0, 2.0, 3.0, 0.0])  # the database's 1-step actions
    sd = train.std()
    # predictions 1, 2, 0 against targets 2, 0, 0
    assert one["nearest"] == pytest.approx(((1 - 2) ** 2 + (2 - 0) ** 2 + 0) / 3 / sd ** 2)
    assert one["mean_action"] == pytest.approx(((1.5 - 2) ** 2 + 1.5 ** 2 + 1.5 ** 2) / 3 / sd ** 2)
    assert one["random_pick"] == pytest.approx(one["mean_action"] + 1.0)
    two = retrieval_action_error(nb, q, db, states, nxt2, frames=np.array([True, False, True]))
    # 2-step: predictions 3, 0 (row 3 is its episode's last) against 2, 0; scale of 3, 5, 3, 0
    sd2 = np.array([3.0, 5.0, 3.0, 0.0]).std()
    assert two["frames"] == 2 and two["nearest"] == pytest.approx((1 + 0) / 2 / sd2 ** 2)
    scaled = retrieval_action_error(nb, q, db[:2], states, nxt1, scale_rows=db)
    assert scaled["nearest"] == pytest.approx(one["nearest"])  # same picks, same scale
    with pytest.raises(ValueError, match="no frames"):
        retrieval_action_error(nb, q, db, states, nxt1, frames=np.zeros(3, bool))


def test_act_scores_with_the_ablations_offline_mode():
    from holodex_cli.ablation.config import SweepConfig
    from holodex_cli.knn.replay import REPORT_MODE

    assert REPORT_MODE == SweepConfig().offline_mode
