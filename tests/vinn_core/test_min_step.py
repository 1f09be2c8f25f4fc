"""Dynamic k (Holo-Dex's deploy-time ``min_action_distance``): move on past a demo's pauses."""

import numpy as np
import pytest

from holodex_cli.vinn_core.retrieval import VinnOptions, last_rows, next_rows
from holodex_cli.vinn_core.vinn import advance_rows, vinn_actions

# two demos: rows 0-4 (a pause at rows 0-2, then moves), rows 5-7
STATES = np.array([[0.0], [0.0], [0.0], [0.5], [1.0], [2.0], [2.0], [2.0]])
EPISODE = np.array([0, 0, 0, 0, 0, 1, 1, 1])


def test_last_rows_are_each_demos_final_frame():
    assert last_rows(EPISODE).tolist() == [4, 4, 4, 4, 4, 7, 7, 7]


def test_rows_move_on_until_far_enough_and_stop_at_the_demos_end():
    rows = advance_rows(np.array([[1], [6]]), np.array([[0.0], [2.0]]), STATES, last_rows(EPISODE), 0.4)
    assert rows.tolist() == [[3], [7]]  # demo 0: first row 0.4 away; demo 1 never moves: its end


def test_vinn_action_skips_the_pause_only_with_min_step():
    nxt = next_rows(EPISODE, 1)
    ids, w = np.array([[0]]), np.array([[1.0]])
    current = np.array([[0.0]])
    plain = vinn_actions(ids, w, STATES, nxt, current)
    dynamic = vinn_actions(ids, w, STATES, nxt, current, last_row=last_rows(EPISODE), min_step=0.75)
    assert plain.tolist() == [[0.0]]  # the pause: a zero action, the hand would stall
    assert dynamic.tolist() == [[1.0]]


def test_min_step_needs_the_last_rows_and_is_validated():
    with pytest.raises(ValueError, match="last_row"):
        vinn_actions(np.array([[0]]), np.array([[1.0]]), STATES, next_rows(EPISODE, 1),
                     np.array([[0.0]]), min_step=0.5)
    with pytest.raises(ValueError, match="`min_step` must be >= 0"):
        VinnOptions(min_step=-1.0).validate()


def test_defaults_are_the_nearest_frame_with_a_recency_buffer():
    o = VinnOptions()
    assert (o.k, o.weighting, o.buffer, o.min_step) == (1, "nearest", 40, 0.1)


def test_movable_rows_marks_a_demos_still_tail():
    from holodex_cli.vinn_core.vinn import movable_rows

    ok = movable_rows(np.array([0, 3, 6]), np.array([[0.0], [0.0], [2.0]]), STATES,
                      last_rows(EPISODE), 0.4)
    # demo 0 moves on from rows 0 and 3; demo 1 ends still at 2.0, where the hand already is
    assert ok.tolist() == [True, True, False]
    assert movable_rows(np.array([6]), np.array([[0.0]]), STATES, last_rows(EPISODE), 0.4).tolist() == [True]
    assert movable_rows(np.array([6]), np.array([[2.0]]), STATES, last_rows(EPISODE), 0.0).tolist() == [True]


def test_search_with_min_step_passes_over_a_finished_demos_tail():
    from holodex_cli.vinn_core.faiss_index import make_faiss_index
    from holodex_cli.vinn_core.retrieval import NeighbourSearch

    # the query's best match is row 6 (demo 1's still end), then row 1 (demo 0's pause)
    emb = np.array([[9, 0], [1, 0], [9, 1], [9, 2], [9, 3], [8, 0], [0, 0], [8, 1]], np.float32)
    q, hand = np.zeros(2, np.float32), np.array([2.0])
    nxt = next_rows(EPISODE, 1)
    plain = NeighbourSearch(make_faiss_index(emb, "flat"), STATES, VinnOptions(buffer=0, min_step=0.0).validate())
    assert plain.search(q, hand).ids.tolist() == [6]
    opts = VinnOptions(buffer=0, min_step=0.4).validate()
    s = NeighbourSearch(make_faiss_index(emb, "flat"), STATES, opts, episode=EPISODE, next_row=nxt)
    assert s.search(q, hand).ids.tolist() == [1]  # demo 0 still has moves left from there
    # where no fetched frame can move the hand, the filter steps aside rather than return nothing
    still = np.array([[2.0]] * 8)
    s2 = NeighbourSearch(make_faiss_index(emb, "flat"), still, opts, episode=EPISODE, next_row=nxt)
    assert s2.search(q, hand).ids.tolist() == [6]
    with pytest.raises(ValueError, match="min_step needs each row's episode and k-ahead row"):
        NeighbourSearch(make_faiss_index(emb, "flat"), STATES, opts)


def test_the_filter_measures_from_what_the_action_moves_from():
    from holodex_cli.vinn_core.retrieval import unfinished

    ids, nxt, last = np.array([0, 6]), next_rows(EPISODE, 1), last_rows(EPISODE)
    here = np.array([2.0])  # demo 1's still tail is where the hand is; demo 0 still has moves
    current = VinnOptions(min_step=0.4, mode="current").validate()
    assert unfinished(ids, here, STATES, nxt, last, current).tolist() == [True, False]
    # relative: from the neighbour's own state, so demo 1's tail is finished wherever the hand is
    relative = current.replace(mode="relative")
    assert unfinished(ids, np.array([0.0]), STATES, nxt, last, relative).tolist() == [True, False]
    # off, or nothing left: every candidate is kept
    assert unfinished(ids, here, STATES, nxt, last, current.replace(min_step=0.0)).tolist() == [True, True]
    assert unfinished(np.array([6, 7]), here, STATES, nxt, last, current).tolist() == [True, True]
