"""Stream alignment: per-message time choice, sorting, the common timeline, latest-frame
lookup with a tolerance, state interpolation, and the min-motion filter. Pure numpy.

All times are int64 nanoseconds. Every stream is sorted (stable) and de-duplicated before it
is used; the timeline runs at ``hz`` over the span where every stream has data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAX_STAMP_LATENCY_NS = 1_000_000_000  # header.stamp further than this from log_time: other clock
MAX_STAMP_AHEAD_NS = 1_000_000_000  # a stamp later than its own log time by more: not one clock
MAX_STAMP_JUMP_BACK_NS = 1_000_000_000  # stamps going back by more (in log order): a clock reset
MAX_STAMP_LEAD_NS = 100_000_000  # stamps ahead of log_time by more (median): stamped later than received
MIN_STAMPED = 0.9  # auto: header.stamp only when set on at least this share of messages
# A message whose time is behind the latest time before it (in file order) by more than this,
# or than OUT_OF_LINE_PERIODS of the stream's median interval, is out of line: a back-dated burst
# (the times come back to the timeline after it) or a clock reset (they do not)
OUT_OF_LINE_NS = 100_000_000
OUT_OF_LINE_PERIODS = 3


@dataclass
class SortedStream:
    times: np.ndarray  # int64, strictly increasing
    index: np.ndarray  # int64, position of each kept sample in the input (file) order
    out_of_order: int = 0  # samples that came earlier in time than their predecessor
    duplicates: int = 0  # samples dropped because another had the same time (the last is kept)


@dataclass
class TimeChoice:
    """One topic's per-message times, where they came from, and why stamps were not used."""

    times: np.ndarray
    source: str  # "header.stamp" or "log_time"
    problem: str | None = None  # what is implausible about the topic's header stamps, if anything


def _s(ns: float) -> str:
    return f"{ns / 1e9:.3g} s"


def stamp_problem(stamps: np.ndarray, log_times: np.ndarray) -> str | None:
    """What makes one topic's header stamps implausible against its log times, or None.

    Log time is the recorder's one clock for every stream, so each stream's stamps are checked
    against it: a median distance over 1 s (another clock), any stamp over 1 s *ahead* of the
    time it was logged (it cannot have been acquired after it was received), or stamps that
    jump back by over 1 s from one logged message to the next (a clock reset mid-recording).
    Messages without a stamp (0) are not checked.
    """
    stamps = np.asarray(stamps, np.int64)
    log_times = np.asarray(log_times, np.int64)
    has = stamps > 0
    if not has.any():
        return None
    order = np.argsort(log_times[has], kind="stable")
    st, lg = stamps[has][order], log_times[has][order]
    offset = st.astype(np.float64) - lg.astype(np.float64)  # float: a far clock overflows int64
    median = float(np.median(offset))
    if abs(median) > MAX_STAMP_LATENCY_NS:
        return (f"header.stamp is {_s(abs(median))} {'ahead of' if median > 0 else 'behind'} "
                f"log_time (median): another clock")
    if median > MAX_STAMP_LEAD_NS:  # acquired after it was received: the camera's clock runs ahead
        return (f"header.stamp is {_s(median)} ahead of log_time (median): stamped later than "
                f"received, another clock")
    ahead = offset > MAX_STAMP_AHEAD_NS
    if ahead.any():
        return (f"header.stamp runs up to {_s(offset.max())} ahead of log_time "
                f"({int(ahead.sum())} of {len(st)} messages, the first at log time "
                f"+{_s(float(lg[np.argmax(ahead)] - lg[0]))})")
    if len(st) >= 2:
        step = np.diff(st.astype(np.float64))
        worst = int(np.argmin(step))
        limit = min(MAX_STAMP_JUMP_BACK_NS, out_of_line_tolerance(st))
        if step[worst] < -limit:
            back = -(offset[worst + 1] - offset[worst])  # how far the clock went back
            what = "a clock reset" if step[worst] < -MAX_STAMP_JUMP_BACK_NS else "a clock reset or back-dated messages"
            return (f"header.stamp jumps back {_s(back)} at log time "
                    f"+{_s(float(lg[worst + 1] - lg[0]))} ({int((step < -limit).sum())} "
                    f"such jump(s)): {what}")
    return None


def out_of_line_tolerance(times: np.ndarray) -> float:
    """How far (ns) a message's time may fall behind the latest before it without being out of line."""
    t = np.sort(np.asarray(times, np.int64))
    step = float(np.median(np.diff(t))) if len(t) >= 2 else 0.0
    return max(float(OUT_OF_LINE_NS), OUT_OF_LINE_PERIODS * step)


@dataclass
class ClockFaults:
    """One stream's messages out of line in time, in file order: what to keep and what was wrong."""

    keep: np.ndarray  # bool, per message in file order
    backdated: int = 0  # messages of back-dated bursts (dropped)
    bursts: int = 0
    after_reset: int = 0  # messages from a clock reset on (dropped: the part before it is kept)
    reset_back_ns: int = 0  # how far the clock went back
    reset_at: int = -1  # the first message (file-order position) after the reset
    disordered: bool = False  # the file stores this stream out of time order: sorting suffices

    @property
    def dropped(self) -> int:
        return self.backdated + self.after_reset

    def describe(self, times: np.ndarray) -> str | None:
        """One line for the warning and the dataset's stats, or None when nothing was dropped."""
        t = np.asarray(times, np.int64)
        parts = []
        if self.bursts:
            parts.append(f"{self.backdated} message(s) in {self.bursts} burst(s) are back-dated (their "
                         f"times fall behind the messages before them, then come back) and are dropped")
        if self.after_reset:
            parts.append(f"the time jumps back {_s(self.reset_back_ns)} at message {self.reset_at} "
                         f"(+{_s(float(t[self.reset_at - 1] - t[0]))} into the stream) and does not "
                         f"come back: a clock reset; the {self.after_reset} message(s) from there on "
                         f"are dropped (the part before it is kept)")
        return "; ".join(parts) or None


def clock_faults(times: np.ndarray) -> ClockFaults:
    """Find one stream's back-dated bursts and clock resets from its times in file order.

    Recorders write messages as they arrive, so each message's time should not fall behind the
    latest one before it by more than ``out_of_line_tolerance``. A run of messages that does and
    then jumps forward again to the timeline is a back-dated burst (dropped); one that does not come
    back is a clock reset (the stream is cut there: the time after it belongs to another clock and
    would interleave with the part before when sorted). A stream with many backward jumps is
    stored out of time order (legal in MCAP): it is only sorted, as before.
    """
    t = np.asarray(times, np.int64)
    n = len(t)
    keep = np.ones(n, bool)
    if n < 3:
        return ClockFaults(keep)
    tol = out_of_line_tolerance(t)
    steps = np.diff(t.astype(np.float64))
    if int((steps < -tol).sum()) > max(3, 0.02 * n):
        return ClockFaults(keep, disordered=True)
    before = np.maximum.accumulate(t)
    before = np.concatenate([t[:1], before[:-1]])  # the latest time before each message
    behind = t.astype(np.float64) < before.astype(np.float64) - tol
    if not behind.any():
        return ClockFaults(keep)
    edges = np.diff(behind.astype(np.int8), prepend=np.int8(0), append=np.int8(0))
    out = ClockFaults(keep)
    for a, b in zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()):
        if b < n and float(t[b]) - float(t[b - 1]) > tol:  # back on the timeline with a jump: a burst
            keep[a:b] = False
            out.backdated += b - a
            out.bursts += 1
        else:
            keep[a:] = False
            out.after_reset, out.reset_at = n - a, a
            out.reset_back_ns = int(before[a] - t[a])
            break
    return out


def choose_time_source(stamps: np.ndarray, log_times: np.ndarray, mode: str = "auto") -> TimeChoice:
    """Per-message times of one topic, their source and any implausibility of its stamps.

    ``auto`` uses ``header.stamp`` when it is set (non-zero) on at least 90% of messages and
    plausible (``stamp_problem``); messages without a stamp then use their log time. Otherwise
    the topic uses ``log_time`` (``problem`` says why, when the stamps were implausible).
    ``header`` forces stamps where set (``problem`` still reported); ``log`` forces log time.
    """
    stamps = np.asarray(stamps, np.int64)
    log_times = np.asarray(log_times, np.int64)
    has = stamps > 0
    if mode == "log" or not has.any():
        return TimeChoice(log_times.copy(), "log_time")
    problem = stamp_problem(stamps, log_times)
    if mode == "auto":
        if has.mean() < MIN_STAMPED:
            return TimeChoice(log_times.copy(), "log_time")
        if problem is not None:
            return TimeChoice(log_times.copy(), "log_time", problem)
    return TimeChoice(np.where(has, stamps, log_times), "header.stamp", problem)


def choose_times(stamps: np.ndarray, log_times: np.ndarray, mode: str = "auto") -> tuple[np.ndarray, str]:
    """``choose_time_source`` as (times, source)."""
    c = choose_time_source(stamps, log_times, mode)
    return c.times, c.source


def sort_stream(times: np.ndarray) -> SortedStream:
    """Stable sort by time; of samples with equal times the last in file order is kept."""
    times = np.asarray(times, np.int64)
    if times.size == 0:
        return SortedStream(times, np.zeros(0, np.int64))
    out_of_order = int(np.count_nonzero(np.diff(times) < 0))
    order = np.argsort(times, kind="stable")
    t = times[order]
    keep = np.ones(t.size, bool)
    keep[:-1] = t[1:] != t[:-1]
    return SortedStream(t[keep], order[keep].astype(np.int64), out_of_order, int(t.size - keep.sum()))


def median_interval(times: np.ndarray) -> int | None:
    """Median spacing of a sorted stream in ns (None with fewer than 2 samples)."""
    return int(np.median(np.diff(times))) if len(times) >= 2 else None


def timeline(streams: list[np.ndarray], hz: float, held: list[np.ndarray] = ()) -> np.ndarray:
    """Ticks at ``hz`` from the latest stream start to the earliest stream end (inclusive).

    ``held`` streams (commands: valid until replaced) must have started but do not end the span.
    """
    if not streams or any(len(s) == 0 for s in [*streams, *held]):
        return np.zeros(0, np.int64)
    start = max(int(s[0]) for s in [*streams, *held])
    end = min(int(s[-1]) for s in streams)
    if end < start:
        return np.zeros(0, np.int64)
    period = int(round(1e9 / hz))
    return start + np.arange((end - start) // period + 1, dtype=np.int64) * period


def latest_at_or_before(times: np.ndarray, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the latest sample at or before each tick, and its age (ns); -1 / max age if none."""
    idx = np.searchsorted(times, ticks, side="right") - 1
    age = np.where(idx >= 0, ticks - times[np.maximum(idx, 0)], np.iinfo(np.int64).max)
    return idx.astype(np.int64), age.astype(np.int64)


def interpolate(times: np.ndarray, values: np.ndarray, ticks: np.ndarray,
                mode: str = "linear") -> tuple[np.ndarray, np.ndarray]:
    """Values at ``ticks`` (linear between neighbours, or the nearest sample) and the gap (ns)
    each value rests on: the bracketing interval (linear) or the distance to the sample (nearest).
    """
    n = len(times)
    if n == 0:
        raise ValueError("cannot interpolate an empty stream")
    if n == 1 or mode == "nearest":
        hi = np.clip(np.searchsorted(times, ticks, side="left"), 0, n - 1)
        lo = np.clip(hi - 1, 0, n - 1)
        pick = np.where(np.abs(times[lo] - ticks) <= np.abs(times[hi] - ticks), lo, hi)
        return values[pick].astype(np.float64), np.abs(times[pick] - ticks)
    i = np.clip(np.searchsorted(times, ticks, side="right") - 1, 0, n - 2)
    t0, t1 = times[i], times[i + 1]
    w = np.clip((ticks - t0) / (t1 - t0).astype(np.float64), 0.0, 1.0)[:, None]
    v = values[i] + w * (values[i + 1] - values[i])
    inside = (ticks >= t0) & (ticks <= t1)
    gap = np.where(inside, t1 - t0, np.maximum(np.abs(ticks - t0), np.abs(ticks - t1)))
    gap = np.where((ticks == t0) | (ticks == t1), 0, gap)  # on a sample: exact
    return v, gap


def min_motion_mask(states: np.ndarray, threshold: float) -> np.ndarray:
    """Keep a row only when the state moved >= threshold (L2) since the last kept row."""
    keep = np.zeros(len(states), bool)
    if len(states) == 0:
        return keep
    if threshold <= 0:
        keep[:] = True
        return keep
    last = states[0]
    keep[0] = True
    for i in range(1, len(states)):
        if np.linalg.norm(states[i] - last) >= threshold:
            keep[i] = True
            last = states[i]
    return keep


@dataclass
class AlignInput:
    """The sorted streams of one episode."""

    frames: dict[str, np.ndarray]  # slot ("image:cam" / "depth:cam") -> sorted times
    frame_tolerance_ns: dict[str, int]
    state_times: np.ndarray
    states: np.ndarray  # (n, D) float64
    state_max_gap_ns: int
    command_times: np.ndarray | None = None
    commands: np.ndarray | None = None


@dataclass
class Alignment:
    """The kept rows of one episode (indices refer to the sorted streams)."""

    ticks: np.ndarray  # every tick of the timeline
    kept: np.ndarray  # tick numbers of the kept rows
    frame_index: dict[str, np.ndarray]  # slot -> index into its sorted stream, per kept row
    frame_age_ns: dict[str, np.ndarray]
    states: np.ndarray  # (n_kept, D)
    commands: np.ndarray | None
    dropped: dict[str, int] = field(default_factory=dict)  # reason -> ticks dropped
    filtered_min_motion: int = 0


def align(inp: AlignInput, hz: float, *, state_sync: str = "linear", min_motion: float = 0.0) -> Alignment:
    streams = [*inp.frames.values(), inp.state_times]
    held = [inp.command_times] if inp.command_times is not None else []
    ticks = timeline(streams, hz, held)
    ok = np.ones(len(ticks), bool)
    dropped: dict[str, int] = {}
    index: dict[str, np.ndarray] = {}
    ages: dict[str, np.ndarray] = {}
    for slot, times in inp.frames.items():
        idx, age = latest_at_or_before(times, ticks)
        stale = (age > inp.frame_tolerance_ns[slot]) & ok
        if stale.any():
            dropped[f"stale {slot}"] = int(stale.sum())
        ok &= ~stale
        index[slot], ages[slot] = idx, age
    states = np.zeros((len(ticks), inp.states.shape[1]))
    if len(ticks):
        states, gap = interpolate(inp.state_times, inp.states, ticks, state_sync)
        bad = (gap > inp.state_max_gap_ns) & ok
        if bad.any():
            dropped["state gap"] = int(bad.sum())
        ok &= ~bad
    commands = None
    if inp.command_times is not None and inp.commands is not None:
        cidx, _ = latest_at_or_before(inp.command_times, ticks)  # commands are held until replaced
        commands = inp.commands[np.maximum(cidx, 0)]
    candidates = np.flatnonzero(ok)
    keep = min_motion_mask(states[candidates], min_motion)
    kept = candidates[keep]
    return Alignment(
        ticks=ticks, kept=kept,
        frame_index={s: i[kept] for s, i in index.items()},
        frame_age_ns={s: a[kept] for s, a in ages.items()},
        states=states[kept], commands=None if commands is None else commands[kept],
        dropped=dropped, filtered_min_motion=int(len(candidates) - keep.sum()))
