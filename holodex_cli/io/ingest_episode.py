"""One recording -> one episode of the dataset, in two passes.

Pass 1 (``read_episode``) reads timing and joint states (no pixels) and aligns them: the kept
ticks and, for each, the one camera/depth message it uses; an episode that cannot be used is
returned skipped, with the reason. Pass 2 (``write_episode``) decodes exactly those messages and
streams rows into the dataset; an episode found unusable there is taken back from the writer.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path
from typing import Callable

import numpy as np

from holodex_cli.errors import InputError
from holodex_cli.io.align import AlignInput, Alignment, align, median_interval
from holodex_cli.io.dataset import CameraSpec, DatasetWriter
from holodex_cli.io.frames import RowAssembler, decode_frames
from holodex_cli.io.ingest_config import STALE_FRAME_PERIODS, STATE_GAP_PERIODS, EpisodeUnusable, IngestConfig
from holodex_cli.io.ingest_options import check_span
from holodex_cli.io.ingest_slots import needs, slots
from holodex_cli.io.ingest_stats import EpisodeOutcome, episode_stats
from holodex_cli.io.messages import IMAGE_KINDS, to_joints
from holodex_cli.io.recording import Recording
from holodex_cli.io.scan import Stream, scan
from holodex_cli.io.sources import Source
from holodex_cli.io.topics import Selection

log = logging.getLogger(__name__)

OnProgress = Callable[[int], None]  # bytes read so far


def _align_input(sel: Selection, streams: dict[str, Stream], cfg: IngestConfig,
                 joint_names: list[str], rec: Recording) -> AlignInput:
    period = int(round(1e9 / cfg.hz))
    frames, tol = {}, {}
    for cam in sel.cameras:
        for key, topic in ((f"image:{cam.name}", cam.topic), (f"depth:{cam.name}", cam.depth_topic)):
            if topic is None:
                continue
            times = streams[topic].times
            frames[key] = times
            step = median_interval(times) or period
            tol[key] = int(cfg.tolerance * 1e9) if cfg.tolerance else STALE_FRAME_PERIODS * step
    state = streams[sel.state]
    values = _reorder(state, joint_names, rec)
    gap = STATE_GAP_PERIODS * (median_interval(state.times) or period)
    inp = AlignInput(frames, tol, state.times, values, gap)
    if sel.command:
        cmd = streams[sel.command]
        inp.command_times, inp.commands = cmd.times, _reorder(cmd, joint_names, rec)
    return inp


def _reorder(stream: Stream, joint_names: list[str], rec: Recording) -> np.ndarray:
    names = stream.names or []
    if names == joint_names:
        return stream.values
    if sorted(names) != sorted(joint_names):
        extra = [n for n in names if n not in joint_names]
        missing = [n for n in joint_names if n not in names]
        diff = "; ".join(f"{what}: {', '.join(ns)}" for what, ns in (("not in the dataset", extra),
                                                                      ("missing", missing)) if ns)
        raise EpisodeUnusable(f"topic {stream.topic} has {len(names)} joints, the dataset has "
                              f"{len(joint_names)} ({diff or 'the same names, repeated'}); all "
                              f"episodes (and the command topic) need the same joints", path=rec.path)
    return stream.values[:, [names.index(n) for n in joint_names]]


def _drop_nonfinite(al: Alignment, cfg: IngestConfig, rec: Recording) -> Alignment:
    """Drop (and count) kept ticks whose state or command is not finite as stored (float32:
    interpolating or storing huge values overflows); with --fail-on-nan refuse instead."""
    bad = np.zeros(len(al.kept), bool)
    for what, values in (("state", al.states), ("command", al.commands)):
        if values is None or not len(values):
            continue
        with np.errstate(over="ignore", invalid="ignore"):
            rows = ~np.isfinite(np.asarray(values, np.float64).astype(np.float32)).all(axis=1)
        if rows.any() and cfg.fail_on_nan:
            i = int(np.flatnonzero(rows)[0])
            raise InputError(f"the {what} at tick {int(al.ticks[al.kept[i]])} ns is not finite as "
                             f"float32 ({values[i].tolist()[:4]}...); without `fail_on_nan` such "
                             f"ticks are dropped", path=rec.path)
        if (rows & ~bad).any():
            al.dropped[f"non-finite {what}"] = int((rows & ~bad).sum())
        bad |= rows
    if not bad.any():
        return al
    keep = ~bad
    return dataclasses.replace(
        al, kept=al.kept[keep], states=al.states[keep],
        commands=None if al.commands is None else al.commands[keep],
        frame_index={s: i[keep] for s, i in al.frame_index.items()},
        frame_age_ns={s: a[keep] for s, a in al.frame_age_ns.items()})


def _no_states_reason(rec: Recording, state: Stream) -> str:
    """Why a joint state topic yielded no usable sample: the real fault, not just "none"."""
    parts = []
    if state.malformed:
        what = "an empty or mis-sized position"
        it = rec.messages([state.topic])
        try:
            for n, m in enumerate(it):
                try:
                    j = to_joints(rec.decode(m))
                except Exception:  # noqa: BLE001 - scan decoded these; describe generically
                    break
                if j.position.size == 0:
                    what = "no positions"
                    break
                if j.names and len(j.names) != j.position.size:
                    what = f"{len(j.names)} names for {j.position.size} positions"
                    break
                if n >= 1000:
                    break
        finally:
            close = getattr(it, "close", None)
            if close:
                close()
        parts.append(f"{state.malformed} of {state.count} messages have {what}")
    if state.nonfinite:
        parts.append(f"{state.nonfinite} of {state.count} messages have non-finite positions (NaN/inf)")
    if not parts:
        return "no valid joint states"
    return f"{state.topic} has no usable joint state: " + "; ".join(parts)


EPOCH_2000_NS = 946_684_800 * 1_000_000_000  # a recorder's clock before this was never set


def _log_clock_hint(streams: dict[str, Stream]) -> str:
    """When the stamps of a stream were set aside for a log time that is itself wrong (1970, or
    one value for every message), a pointer to `time_source` header; else ''."""
    for t, st in streams.items():
        if not (st.stamp_problem and st.time_source.startswith("log_time")):
            continue
        times = st.times
        if st.count >= 2 and len(times) < 2:
            what = "holds one value for every message"
        elif len(times) and int(times[0]) < EPOCH_2000_NS:
            what = f"reads {_date(int(times[0]))}"
        else:
            continue
        return (f"; the log time of {t} {what} (an unset recorder clock?) where its header.stamp "
                f"looks sane: `time_source` header uses the stamps")
    return ""


def _date(ns: int) -> str:
    import datetime

    return datetime.datetime.fromtimestamp(ns / 1e9, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def _thin_camera(sel: Selection, streams: dict[str, Stream], rec: Recording) -> str | None:
    """A camera (or depth) stream with fewer than two distinct frame times spans no time, so no
    tick can use it: the reason, naming it and how to leave it out; else None."""
    for cam in sel.cameras:
        for what, topic in (("camera", cam.topic), ("depth of camera", cam.depth_topic)):
            if topic is None or len(streams[topic].times) >= 2:
                continue
            n = streams[topic].count
            others = [t.name for t in rec.topics().values() if t.kind in IMAGE_KINDS and t.count >= 2
                      and t.name != topic and t.name != cam.depth_topic]
            keep = [c.topic for c in sel.cameras if c.topic != topic and len(streams[c.topic].times) >= 2]
            fix = (f"leave it out with `camera_topic` naming the cameras to keep ({', '.join(keep or others)})"
                   if keep or others else "this recording has no other camera to use instead")
            if what != "camera":
                fix = "leave the depth out with `no_depth`"
            return (f"{what} {cam.name} ({topic}) has {n} message(s): a single frame spans no time, "
                    f"so no tick can use it; {fix}")
    return None


def _camera_after_state(sel: Selection, streams: dict[str, Stream], cfg: IngestConfig) -> dict[str, str]:
    """Cameras whose frames run on past the last joint state: their clock may run ahead of the
    state's (then every frame is paired with a later state). A warning per topic."""
    state = streams[sel.state].times
    out: dict[str, str] = {}
    if len(state) < 2:
        return out
    for cam in sel.cameras:
        times = streams[cam.topic].times
        if len(times) < 2:
            continue
        step = median_interval(times) or 0
        tol = max(int(cfg.tolerance * 1e9) if cfg.tolerance else STALE_FRAME_PERIODS * step, 200_000_000)
        end, start = int(times[-1] - state[-1]), int(times[0] - state[0])
        if end <= tol:
            continue
        after = int((times > state[-1]).sum())
        text = (f"{after} frame(s) of camera {cam.name} are stamped after the last joint state, "
                f"the last {end / 1e9:.3g} s after it")
        if abs(end - start) <= tol:
            text += (f", and its first frame as far after the first state: its clock may run "
                     f"{end / 1e9:.3g} s ahead of the state's, which pairs each frame with the state "
                     f"of that much later; check the stamps (`time_source`)")
        out[cam.topic] = text
    return out


def read_episode(src: Source, rec: Recording, sel: Selection, cfg: IngestConfig,
                 joint_names: list[str] | None, on_progress: OnProgress) -> tuple[EpisodeOutcome, list[str]]:
    """Pass 1: the episode's streams and alignment (``outcome.skipped`` says why it is unusable),
    and its joint names (``joint_names``, the dataset's, when given)."""
    try:
        streams = scan(rec, sel.topics, time_source=cfg.time_source,
                       fail_on_nan=cfg.fail_on_nan, on_progress=on_progress)
    except OverflowError as e:  # a stamp or log time beyond int64 nanoseconds
        raise InputError(f"a message time does not fit in int64 nanoseconds ({e}); the "
                         f"recording's clock is corrupt: try `time_source` log or header",
                         path=rec.path) from None
    state = streams[sel.state]
    outcome = EpisodeOutcome(src, rec.truncation, streams)
    names = joint_names or list(state.names or [])
    hint = _log_clock_hint(streams)

    def skip(reason: str) -> tuple[EpisodeOutcome, list[str]]:
        return outcome.skip(reason + hint), names

    if len(state.times) == 0:
        return skip(_no_states_reason(rec, state))
    repeated = sorted({n for n in state.names or [] if (state.names or []).count(n) > 1})
    if repeated:
        return skip(f"{sel.state} names the joint(s) {', '.join(repeated)} more than "
                    f"once; one of each would be lost (fix the publisher's names)")
    if "holds one value" in hint:
        return skip("the streams cannot be aligned on their log times")
    thin = _thin_camera(sel, streams, rec)
    if thin:
        return skip(thin)
    try:
        check_span([streams[t].times for t in sel.topics if t != sel.command], cfg.hz, rec.path)
    except InputError as e:
        raise InputError(str(e) + hint) from None
    outcome.clock_warnings = {t: st.clock_fault for t, st in streams.items() if st.clock_fault}
    for t, text in _camera_after_state(sel, streams, cfg).items():
        log.warning("%s: %s", rec.path, text)
        outcome.clock_warnings[t] = "; ".join(filter(None, (outcome.clock_warnings.get(t), text)))
    al = align(_align_input(sel, streams, cfg, names, rec), cfg.hz, state_sync=cfg.state_sync,
               min_motion=cfg.min_motion)
    al = _drop_nonfinite(al, cfg, rec)
    outcome.alignment = al
    if len(al.ticks) == 0:
        return skip("the streams do not overlap in time")
    if len(al.kept) < cfg.skip + 1:
        return skip(f"too short for `skip` {cfg.skip}: {len(al.kept)} frame(s) kept, "
                    f"needs at least {cfg.skip + 1}")
    return outcome, names


def write_episode(outcome: EpisodeOutcome, rec: Recording, sel: Selection, specs: list[CameraSpec],
                  writer: DatasetWriter, cfg: IngestConfig, *, sha256: str, scratch: Path,
                  on_progress: OnProgress) -> EpisodeOutcome:
    """Pass 2: decode the kept ticks' frames and stream the rows into ``writer`` (``scratch``:
    where frames that arrive ahead of their row may spill)."""
    al = outcome.alignment
    assert al is not None, "write_episode needs read_episode's alignment"
    src = outcome.source
    episode_slots = slots(sel, specs, rec, sized=cfg.size is not None)
    writer.begin_episode(src.name, source=str(src.path), sha256=sha256, metadata=rec.metadata())

    def flush(rows: np.ndarray, stacks: dict[str, np.ndarray]) -> None:
        writer.append(
            images={k.split(":", 1)[1]: v for k, v in stacks.items() if k.startswith("image:")},
            depth={k.split(":", 1)[1]: v for k, v in stacks.items() if k.startswith("depth:")} or None,
            states=al.states[rows], timestamps=al.ticks[al.kept[rows]], tick_index=al.kept[rows],
            commands=None if al.commands is None else al.commands[rows])
        outcome.rows_written += len(rows)

    assembler = RowAssembler(len(al.kept), [s.key for s in episode_slots.values()], flush, scratch)
    workers = cfg.workers or min(4, os.cpu_count() or 1)
    try:
        outcome.corrupt = decode_frames(rec, episode_slots, needs(sel, outcome.streams, al), assembler,
                                        workers=workers, on_progress=on_progress)
    except EpisodeUnusable as e:  # found in pass 2 (an image changed size): take it back
        writer.discard_episode()
        outcome.rows_written = 0
        return outcome.skip(e.reason)
    finally:
        assembler.close()
    info = writer.end_episode(stats=episode_stats(outcome, cfg))
    if info.length == 0:
        return outcome.skip("no frame of the kept ticks could be decoded")
    outcome.info = info
    return outcome
