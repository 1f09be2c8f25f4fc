import numpy as np
import pytest

from holodex_cli.vinn_core.metrics import ActionScale, mean_action_mse, vinn_offline, zscored_mse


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
