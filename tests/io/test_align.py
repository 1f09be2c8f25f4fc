import numpy as np
import pytest

from holodex_cli.io.align import (AlignInput, align, choose_times, interpolate, latest_at_or_before,
                                  min_motion_mask, sort_stream, timeline)

MS = 1_000_000
S = 1_000_000_000


def test_choose_times_prefers_sane_header_stamps():
    log = np.array([10, 20, 30]) * MS + 5 * MS
    stamps = np.array([10, 20, 30]) * MS
    t, src = choose_times(stamps, log)
    assert src == "header.stamp" and t.tolist() == stamps.tolist()
    # missing stamps on a few messages fall back per message
    t, src = choose_times(np.array([10 * MS, 0, 30 * MS] * 10), np.tile(log, 10))
    assert src == "log_time"  # only 2/3 stamped: not sane
    # stamps on another clock (sim time near 0) are not used
    t, src = choose_times(np.array([1, 2, 3]) * S, np.array([1, 2, 3]) * S + 1_700_000_000 * S)
    assert src == "log_time" and t[0] == S + 1_700_000_000 * S
    assert choose_times(stamps, log, "log")[1] == "log_time"
    far = np.array([1, 2, 3]) * S
    assert choose_times(far, far + 100 * S, "header")[1] == "header.stamp"


def test_sort_stream_sorts_and_keeps_last_duplicate():
    s = sort_stream(np.array([30, 10, 20, 20, 40, 35]))
    assert s.times.tolist() == [10, 20, 30, 35, 40]
    assert s.index.tolist() == [1, 3, 0, 5, 4]  # of the two 20s, the later one (index 3)
    assert s.out_of_order == 2 and s.duplicates == 1


def test_timeline_spans_the_overlap():
    a = np.array([0, 100, 200, 1000]) * MS
    b = np.array([150, 900]) * MS
    ticks = timeline([a, b], hz=5)
    assert (ticks / MS).tolist() == [150, 350, 550, 750]
    assert timeline([a, np.array([2000 * MS])], hz=5).size == 0
    assert timeline([a, np.zeros(0, np.int64)], hz=5).size == 0
    assert (timeline([a], hz=5, held=[np.array([450 * MS])]) / MS).tolist() == [450, 650, 850]


def test_latest_at_or_before_and_age():
    frames = np.array([0, 33, 66, 100]) * MS
    idx, age = latest_at_or_before(frames, np.array([0, 40, 66, 99, 150]) * MS)
    assert idx.tolist() == [0, 1, 2, 2, 3]
    assert (age / MS).tolist() == [0, 7, 0, 33, 50]
    idx, age = latest_at_or_before(frames, np.array([-1]))
    assert idx[0] == -1 and age[0] == np.iinfo(np.int64).max


def test_interpolate_linear_is_exact_for_linear_motion_and_nearest_picks():
    t = np.array([0, 10, 20, 40]) * MS
    v = np.stack([t / MS * 0.5, -t / MS], axis=1).astype(float)
    ticks = np.array([0, 5, 10, 31, 40]) * MS
    out, gap = interpolate(t, v, ticks, "linear")
    np.testing.assert_allclose(out[:, 0], ticks / MS * 0.5)
    np.testing.assert_allclose(out[:, 1], -ticks / MS)
    assert (gap / MS).tolist() == [0, 10, 0, 20, 0]  # 0 on a sample, else the bracketing interval
    out, gap = interpolate(t, v, ticks, "nearest")
    assert out[:, 0].tolist() == [0, 0, 5, 20, 20] and (gap / MS).tolist() == [0, 5, 0, 9, 0]


def test_min_motion_mask_measures_from_last_kept():
    states = np.array([[0.0], [0.05], [0.11], [0.12], [0.3], [0.31]])
    assert min_motion_mask(states, 0.1).tolist() == [True, False, True, False, True, False]
    assert min_motion_mask(states, 0.0).all()


def _input(**kw):
    cam = np.arange(0, 1001, 100) * MS
    st = np.arange(0, 1001, 10) * MS
    defaults = dict(frames={"image:a": cam}, frame_tolerance_ns={"image:a": 300 * MS}, state_times=st,
                    states=(st[:, None] / S).astype(float), state_max_gap_ns=50 * MS)
    defaults.update(kw)
    return AlignInput(**defaults)


def test_align_drops_stale_frames_and_state_gaps():
    cam = np.array([0, 100, 200, 700, 800, 900, 1000]) * MS  # no frames 300..600
    st = np.concatenate([np.arange(0, 401, 10), np.arange(600, 1001, 10)]) * MS  # hole 400..600
    al = align(_input(frames={"image:a": cam}, state_times=st, states=(st[:, None] / S).astype(float)), hz=10)
    kept_ms = (al.ticks[al.kept] / MS).tolist()
    # 300..500: the frame of 200 ms is <= 300 ms old; 600 is stale; 500 sits in the state hole
    assert kept_ms == [0, 100, 200, 300, 400, 700, 800, 900, 1000]
    assert al.dropped == {"stale image:a": 1, "state gap": 1}
    np.testing.assert_allclose(al.states[:, 0], np.array(kept_ms) / 1000)
    assert al.frame_index["image:a"].tolist() == [0, 1, 2, 2, 2, 3, 4, 5, 6]
    assert (al.frame_age_ns["image:a"] / MS).tolist() == [0, 0, 0, 100, 200, 0, 0, 0, 0]


def test_align_min_motion_and_commands_held():
    cmd_t = np.array([0, 450]) * MS
    al = align(_input(command_times=cmd_t, commands=np.array([[7.0], [9.0]])), hz=10, min_motion=0.25)
    assert (al.ticks[al.kept] / MS).tolist() == [0, 300, 600, 900]
    assert al.filtered_min_motion == 7
    assert al.commands[:, 0].tolist() == [7.0, 7.0, 9.0, 9.0]  # held past the last command
    late = align(_input(command_times=np.array([150 * MS]), commands=np.array([[1.0]])), hz=10)
    assert (late.ticks[0] / MS) == 150  # the span starts once every stream (commands too) has data


@pytest.mark.parametrize("mode", ["linear", "nearest"])
def test_single_sample_state(mode):
    out, gap = interpolate(np.array([5]), np.array([[1.0, 2.0]]), np.array([5, 6]), mode)
    assert out.tolist() == [[1.0, 2.0], [1.0, 2.0]] and gap.tolist() == [0, 1]
