import math

import numpy as np
import pytest

from holodex_cli.vinn_core.offline import local_next, offline_eval

# Two training demos: A has rows 0-2 (states 0, 1, 3), B rows 3-4 (states 5, 7); 1-D embeddings.
TRAIN_EMB = np.array([[0.0], [1.0], [2.0], [10.0], [11.0]])
TRAIN_STATES = np.array([[0.0], [1.0], [3.0], [5.0], [7.0]])
TRAIN_NEXT = np.array([1, 2, 2, 4, 4])  # k=1 ahead, clamped at each demo's last row
# One held-out demo of two frames: states 0.5 -> 1.5, so its true actions are [1, 0].
QUERY_EMB = np.array([[0.4], [10.2]])
QUERY_STATES = np.array([[0.5], [1.5]])
QUERY_NEXT = np.array([1, 1])
# training actions [1, 2, 0, 2, 0]: mean 1, variance 0.8
VAR = 0.8


def run(**kw):
    return offline_eval(TRAIN_EMB, TRAIN_STATES, TRAIN_NEXT, QUERY_EMB, QUERY_STATES, QUERY_NEXT,
                        threads=1, **kw)


def test_hand_computed_mse_per_k():
    res = run(ks=[1, 2])
    # k=1: q0 -> row 0 (future state 1): 1 - 0.5 = 0.5 vs 1; q1 -> row 3 (future 7): 7 - 1.5 vs 0
    k1 = ((0.5 - 1.0) ** 2 + (5.5 - 0.0) ** 2) / 2 / VAR
    # k=2, softmax(-d): q0 -> rows 0 (d=.4, future 1) and 1 (d=.6, future 3); q1 -> rows 3, 4 (both 7)
    w0 = math.exp(-0.4) / (math.exp(-0.4) + math.exp(-0.6))
    q0 = w0 * 1.0 + (1 - w0) * 3.0 - 0.5
    k2 = ((q0 - 1.0) ** 2 + 5.5 ** 2) / 2 / VAR
    assert res.ks == [1, 2]
    assert res.mse == pytest.approx([k1, k2], rel=1e-6)
    assert res.mean_action_mse == pytest.approx(((1 - 1) ** 2 + (0 - 1) ** 2) / 2 / VAR)
    assert res.at(2) == pytest.approx(k2) and res.at(7) == pytest.approx(k2)
    assert (res.num_train, res.num_queries) == (5, 2)


def test_relative_mode_uses_the_neighbours_actions():
    res = run(ks=[1], mode="relative")
    # q0 -> row 0 (action 1, true 1); q1 -> row 3 (action 2, true 0)
    assert res.mse == pytest.approx([(0.0 + 4.0) / 2 / VAR])


def test_ks_beyond_the_training_set_are_dropped():
    assert run(ks=range(1, 20)).ks == [1, 2, 3, 4, 5]
    with pytest.raises(ValueError, match="no usable k"):
        offline_eval(TRAIN_EMB[:1], TRAIN_STATES[:1], [0], QUERY_EMB, QUERY_STATES, QUERY_NEXT,
                     ks=[3])


def test_z_scoring_weights_every_dimension_alike():
    # duplicate the state dimension at 100x the scale: the z-scored MSE must not change
    scaled = lambda s: np.concatenate([s, 100 * s], axis=1)  # noqa: E731
    a = run(ks=[1, 2])
    b = offline_eval(TRAIN_EMB, scaled(TRAIN_STATES), TRAIN_NEXT, QUERY_EMB, scaled(QUERY_STATES),
                     QUERY_NEXT, ks=[1, 2], threads=1)
    assert b.mse == pytest.approx(a.mse, rel=1e-9)


def test_local_next_maps_dataset_rows_to_positions():
    nxt = np.array([1, 2, 2, 4, 4, 6, 6])  # dataset of two episodes: rows 0-2, 3-4 and 5-6
    rows = np.array([5, 6, 0, 1, 2])  # episodes listed out of order
    assert local_next(rows, nxt).tolist() == [1, 1, 3, 4, 4]
    with pytest.raises(ValueError, match="whole episodes"):
        local_next(np.array([0, 1]), nxt)
