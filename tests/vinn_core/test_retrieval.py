"""VINN neighbour choice and action against hand-computed examples."""

import math

import numpy as np
import pytest

from holodex_cli.vinn_core.faiss_index import make_faiss_index
from holodex_cli.vinn_core.retrieval import NeighbourSearch, RecencyBuffer, VinnOptions, next_rows
from holodex_cli.vinn_core.vinn import neighbour_weights, vinn_actions

# Four frames with 2-d embeddings; from the query (0, 0) they are 0, 3, 4 and sqrt(200) away.
EMB = np.array([[0, 0], [3, 0], [0, 4], [10, 10]], dtype=np.float32)
STATES = np.array([[0.0], [1.0], [2.0], [3.0]], dtype=np.float32)
EPISODE = np.array([0, 0, 1, 1])  # two episodes of two frames
Q = np.zeros(2, np.float32)


def search(**options):
    options.setdefault("min_step", 0.0)  # the movable-frame filter has its own tests (test_min_step)
    options.setdefault("state_weight", 0.0)  # images only unless a test asks for the state term
    return NeighbourSearch(make_faiss_index(EMB, "flat"), STATES, VinnOptions(**options).validate(),
                           episode=EPISODE, next_row=next_rows(EPISODE, 1))


def test_true_euclidean_distances_not_faiss_squared_ones():
    nb = search(k=3).search(Q, np.zeros(1))
    assert nb.ids.tolist() == [0, 1, 2]
    np.testing.assert_allclose(nb.image_distances, [0.0, 3.0, 4.0])  # FAISS gave 0, 9, 16
    w = neighbour_weights(nb.distances[None], "softmax", 1.0)[0]
    z = 1 + math.exp(-3) + math.exp(-4)
    np.testing.assert_allclose(w, [1 / z, math.exp(-3) / z, math.exp(-4) / z])
    squared = neighbour_weights(np.array([[0.0, 9.0, 16.0]]), "softmax", 1.0)[0]
    assert not np.allclose(w, squared)


def test_vinn_action_hand_computed():
    nb = search(k=3, temperature=2.0).search(Q, np.zeros(1))
    w = neighbour_weights(nb.distances[None], "softmax", 2.0)[0]
    z = 1 + math.exp(-1.5) + math.exp(-2)
    w_hand = np.array([1, math.exp(-1.5), math.exp(-2)]) / z
    np.testing.assert_allclose(w, w_hand)
    nxt = next_rows(EPISODE, 1)
    assert nxt.tolist() == [1, 1, 3, 3]  # clamped at each episode's last frame
    # current: sum w s[t*+1] - s_t with s_t = 0.5; neighbours 0,1,2 -> futures 1, 1, 3
    a = vinn_actions(nb.ids[None], w[None], STATES, nxt, current=np.array([[0.5]]), mode="current")
    np.testing.assert_allclose(a, [[w_hand[0] * 1 + w_hand[1] * 1 + w_hand[2] * 3 - 0.5]])
    # relative: sum w (s[t*+1] - s[t*]) = w0 (1 - 0) + w1 (1 - 1) + w2 (3 - 2)
    r = vinn_actions(nb.ids[None], w[None], STATES, nxt, mode="relative")
    np.testing.assert_allclose(r, [[w_hand[0] + w_hand[2]]])
    u = neighbour_weights(nb.distances[None], "uniform")[0]
    np.testing.assert_allclose(u, [1 / 3] * 3)
    assert neighbour_weights(nb.distances[None], "nearest")[0].tolist() == [1.0, 0.0, 0.0]


def test_next_rows_clamps_within_each_episode():
    assert next_rows(np.array([5, 5, 5, 2, 2, 9]), 2).tolist() == [2, 2, 2, 4, 4, 5]
    assert next_rows(np.array([5, 5, 5, 2, 2, 9]), 0).tolist() == [0, 1, 2, 3, 4, 5]
    assert next_rows(np.array([], dtype=int), 3).tolist() == []


def test_recency_buffer_walks_through_the_demo():
    s = search(k=1, weighting="nearest", buffer=2)
    picks = []
    for _ in range(4):
        nb = s.search(Q, np.zeros(1))
        s.remember(nb.ids, np.ones(len(nb.ids)))
        picks.append(int(nb.ids[0]))
    assert picks == [0, 1, 2, 0]  # never one of the last two picks
    s.reset()
    assert int(s.search(Q, np.zeros(1)).ids[0]) == 0


def test_buffer_larger_than_index_falls_back_to_plain_search():
    s = search(k=2, buffer=10)
    for _ in range(3):
        nb = s.search(Q, np.zeros(1))
        assert len(nb.ids) == 2
        s.remember(nb.ids, np.ones(2))
    buf = RecencyBuffer(3)
    buf.add(np.array([1, 2, 3, 4]))
    assert buf.contains(np.array([1, 2, 4])).tolist() == [False, True, True]


def test_state_term_reranks_by_combined_distance():
    # state 3.0, λ = 10: combined = image + 10 |3 - s_i| = 30, 23, 14, 14.14
    nb = search(k=2, state_weight=10.0).search(Q, np.array([3.0]))
    assert nb.ids.tolist() == [2, 3]
    np.testing.assert_allclose(nb.distances, [14.0, math.sqrt(200)])
    np.testing.assert_allclose(nb.state_distances, [1.0, 0.0])
    # without the state term the image alone decides
    assert search(k=2).search(Q, np.array([3.0])).ids.tolist() == [0, 1]


def test_fetch_counts():
    assert VinnOptions(k=5, buffer=0, min_step=0.0, state_weight=0.0).fetch_count() == 5
    assert VinnOptions(k=1, buffer=10, min_step=0.0, state_weight=0.0).fetch_count() == 11
    assert VinnOptions(k=1, buffer=10, min_step=0.0, state_weight=3.0).fetch_count() == 64
    assert VinnOptions(k=5, buffer=10, state_weight=1.0).fetch_count() == 64
    assert VinnOptions(k=5, buffer=0, state_weight=1.0, candidates=500).fetch_count() == 500
    # the movable-frame filter drops candidates too, so it fetches as widely as the state term
    assert VinnOptions(k=1, buffer=20).fetch_count() == 84
    assert VinnOptions().fetch_count() == 164


@pytest.mark.parametrize("change, message", [
    ({"k": 0}, "`k` must be an integer >= 1"),
    ({"weighting": "max"}, "unknown `weighting` 'max'"),
    ({"temperature": 0.0}, "`temperature` must be > 0"),
    ({"mode": "absolute"}, "unknown `mode` 'absolute'"),
    ({"buffer": -1}, "`buffer` must be an integer >= 0"),
    ({"state_weight": -0.5}, "`state_weight` must be >= 0"),
    ({"k_ahead": -2}, "`k_ahead` must be an integer >= 0"),
    ({"colour": 1}, "unknown VINN option"),
])
def test_bad_options(change, message):
    with pytest.raises(ValueError, match=message):
        VinnOptions().replace(**change)


def test_follow_moves_along_the_chosen_demo_between_queries():
    # six frames, two demos of three; the query always matches row 0 best
    emb = np.array([[0, 0], [5, 0], [6, 0], [1, 0], [7, 0], [8, 0]], dtype=np.float32)
    states = np.arange(6, dtype=np.float32)[:, None]
    episode = np.array([0, 0, 0, 1, 1, 1])
    opts = VinnOptions(k=1, weighting="nearest", buffer=0, follow=2, min_step=0.0,
                       state_weight=0.0).validate()
    s = NeighbourSearch(make_faiss_index(emb, "flat"), states, opts, episode=episode)
    picks = [int(s.search(Q, np.zeros(1)).ids[0]) for _ in range(5)]
    # query -> row 0; follow two ticks (rows 1, 2); query again -> row 0; follow -> row 1
    assert picks == [0, 1, 2, 0, 1]
    s.reset()
    assert int(s.search(Q, np.zeros(1)).ids[0]) == 0
    # a followed demo stops at its last row instead of running into the next demo
    s2 = NeighbourSearch(make_faiss_index(emb, "flat"), states, opts.replace(follow=4), episode=episode)
    far = np.array([1.0, 0.0], np.float32)  # nearest: row 3, the first frame of demo 1
    picks = [int(s2.search(far, np.zeros(1)).ids[0]) for _ in range(4)]
    assert picks == [3, 4, 5, 5]


def test_follow_needs_the_episode_column_and_is_validated():
    with pytest.raises(ValueError, match="follow needs each row's episode"):
        NeighbourSearch(make_faiss_index(EMB, "flat"), STATES,
                        VinnOptions(follow=1, min_step=0.0).validate())
    with pytest.raises(ValueError, match="`follow` must be an integer >= 0"):
        VinnOptions(follow=-1).validate()
    assert VinnOptions().follow == 0  # off by default: it did not beat re-querying (bench/)
