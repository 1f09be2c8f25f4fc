"""``holodex ingest``: recordings -> an aligned, filtered dataset (see holodex_cli.io.dataset).

Per recording (one episode): select topics, pass 1 reads timing and joint states (no pixels),
the alignment picks the kept ticks and, for each, the one camera/depth message it uses; pass 2
decodes exactly those messages and streams rows into the dataset. Everything is written inside
an atomic directory, so a failed or killed ingest leaves no partial dataset.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from holodex_cli.artifacts import atomic_directory, provenance, sha256_file
from holodex_cli.errors import InputError, LossyResult, UsageError
from holodex_cli.io.align import AlignInput, Alignment, align, median_interval
from holodex_cli.io.dataset import CameraSpec, DatasetWriter
from holodex_cli.io.frames import Crop, RowAssembler, Slot, decode_frames
from holodex_cli.io.ingest_options import check_bounds, check_span
from holodex_cli.io.ingest_stats import EpisodeOutcome, episode_stats, summarise
from holodex_cli.io.messages import to_joints
from holodex_cli.io.recording import Recording
from holodex_cli.io.scan import Stream, scan
from holodex_cli.io.sources import Source, resolve_sources
from holodex_cli.io.topics import Selection, select_topics
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)

STALE_FRAME_PERIODS = 3  # default tolerance: a camera frame may be this many frame periods old
STATE_GAP_PERIODS = 5  # interpolating across a larger hole in the joint states drops the tick


class EpisodeUnusable(InputError):
    """One recording cannot join the dataset (the others can): ingest skips it and reports why
    in the manifest's ``skipped_episodes``; only when every episode is unusable is it an error."""

    def __init__(self, reason: str, *, path: object | None = None):
        self.reason = reason  # without the path: the skipped-episode entry names the source
        super().__init__(reason, path=path)


def _fits(crop: Crop | None, hw: tuple[int, int]) -> bool:
    return crop is None or (crop[0] + crop[2] <= hw[1] and crop[1] + crop[3] <= hw[0])


@dataclass
class _Slot(Slot):
    """A slot whose frames may change size within the recording where they are resized anyway
    (--size, or a crop that still fits); otherwise a size change makes the episode unusable."""

    def process(self, pixels: np.ndarray) -> np.ndarray:
        hw = (int(pixels.shape[0]), int(pixels.shape[1]))
        if hw == self.source_hw:
            return super().process(pixels)
        if self.size is None or not _fits(self.crop, hw):
            hint = ("pass --size S to store every frame at S x S" if self.size is None else
                    f"the crop {','.join(map(str, self.crop or ()))} does not fit the new size")
            raise EpisodeUnusable(f"{self.topic}: image size changed from {self.source_hw[1]}x"
                                  f"{self.source_hw[0]} to {hw[1]}x{hw[0]} within the recording; {hint}")
        return Slot.process(dataclasses.replace(self, source_hw=hw), pixels)


@dataclass
class IngestConfig:
    cameras: dict[str, str | None] = field(default_factory=dict)  # topic -> camera name (None: default)
    depth: dict[str, str] = field(default_factory=dict)  # depth topic -> camera name
    no_depth: bool = False
    state: str | None = None
    command: str | None = None
    hz: float = 5.0
    state_sync: str = "linear"  # or "nearest"
    tolerance: float | None = None  # max camera frame age in seconds (None: 3 frame periods)
    min_motion: float = 0.0  # L2 joint motion (rad) needed since the last kept frame
    # frame-skip k stored as the policies' default: at 5 Hz, 2 ticks (0.4 s) ahead did better in
    # closed loop than 1 (spin, dev seeds 2000/3000: 74/90 -> 84/90; README "Results")
    skip: int = 2
    crop: dict[str, Crop] = field(default_factory=dict)  # camera name (or "*") -> x, y, w, h
    size: int | None = None  # stored images are size x size
    time_source: str = "auto"  # "auto" | "header" | "log"
    salvage: bool = False
    fail_on_nan: bool = False
    workers: int = 0  # image decoding threads (0: min(4, CPU count))

    def validate(self) -> None:
        check_bounds(self)


def _camera_specs(sel: Selection, cfg: IngestConfig) -> list[CameraSpec]:
    unknown = [c for c in cfg.crop if c != "*" and c not in {cam.name for cam in sel.cameras}]
    if unknown:
        raise UsageError(f"--crop for unknown camera {unknown[0]!r}; cameras: "
                         f"{', '.join(c.name for c in sel.cameras)}")
    specs = []
    for cam in sel.cameras:
        probe = sel.probes[cam.topic]
        crop = cfg.crop.get(cam.name, cfg.crop.get("*"))
        if crop is not None:
            from holodex_cli.imageops import check_crop  # (loads torch: only when cropping)

            try:
                check_crop(crop, probe.height, probe.width)
            except ValueError as e:
                raise UsageError(f"camera {cam.name}: {e}") from None
        h, w = (crop[3], crop[2]) if crop else (probe.height, probe.width)
        if cfg.size:
            h = w = cfg.size
        specs.append(CameraSpec(name=cam.name, topic=cam.topic, height=h, width=w,
                                source_height=probe.height, source_width=probe.width, crop=crop,
                                depth_topic=cam.depth_topic, encoding=probe.encoding))
    return specs


def _depth_crop(crop: Crop | None, colour_hw: tuple[int, int], depth_hw: tuple[int, int]) -> Crop | None:
    """The colour crop in depth pixels (scaled when the depth image has another size)."""
    if crop is None or colour_hw == depth_hw:
        return crop
    sy, sx = depth_hw[0] / colour_hw[0], depth_hw[1] / colour_hw[1]
    x, y, w, h = crop
    return (int(round(x * sx)), int(round(y * sy)), max(1, int(round(w * sx))), max(1, int(round(h * sy))))


def _slots(sel: Selection, specs: list[CameraSpec], rec: Recording) -> dict[str, Slot]:
    """topic -> slot, for every stored image stream (resize only where the size changes)."""
    kinds = {t: info.kind or "" for t, info in rec.topics().items()}
    out: dict[str, Slot] = {}
    for cam, spec in zip(sel.cameras, specs):
        size = (spec.height, spec.width)
        c = sel.probes[cam.topic]
        out[cam.topic] = _Slot(f"image:{cam.name}", cam.topic, kinds[cam.topic], False, (c.height, c.width),
                               spec.crop, size if spec.crop or size != (c.height, c.width) else None)
        if cam.depth_topic:
            d = sel.probes[cam.depth_topic]
            crop = _depth_crop(spec.crop, (c.height, c.width), (d.height, d.width))
            out[cam.depth_topic] = _Slot(f"depth:{cam.name}", cam.depth_topic, kinds[cam.depth_topic], True,
                                         (d.height, d.width), crop,
                                         size if crop or size != (d.height, d.width) else None)
    return out


class _Hasher:
    """sha256 of a source's files, computed on a thread while the recording is read."""

    def __init__(self, files: list[Path]):
        self.files = files
        self._pool = ThreadPoolExecutor(max_workers=1)
        self._futures: list[Future] = [self._pool.submit(sha256_file, f) for f in files]

    def result(self) -> tuple[str, list[dict[str, str]]]:
        digests = [f.result() for f in self._futures]
        self._pool.shutdown()
        entries = [{"path": str(p.resolve()), "sha256": d} for p, d in zip(self.files, digests)]
        if len(digests) == 1:
            return digests[0], entries
        return hashlib.sha256("".join(digests).encode()).hexdigest(), entries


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
                             f"float32 ({values[i].tolist()[:4]}...); without --fail-on-nan such "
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


def _discard_episode(writer: DatasetWriter) -> None:
    """Take back the rows the current episode has written (it turned out unusable half-way)."""
    ep = writer._current  # noqa: SLF001 - the writer has no public way to abandon an episode
    if ep is None:
        return
    for f in writer._files.values():  # noqa: SLF001
        row_bytes = f.dtype.itemsize * int(np.prod(f.row_shape, dtype=np.int64))
        f._f.flush()
        f._f.truncate(ep.start * row_bytes)
        f._f.seek(ep.start * row_bytes)
        f.rows = ep.start
    writer._rows = ep.start  # noqa: SLF001
    writer._current = None  # noqa: SLF001


def _needs(sel: Selection, streams: dict[str, Stream], al: Alignment) -> dict[str, dict[int, list[int]]]:
    """topic -> message ordinal -> the dataset rows (within the episode) that use it."""
    out: dict[str, dict[int, list[int]]] = {}
    for cam in sel.cameras:
        for key, topic in ((f"image:{cam.name}", cam.topic), (f"depth:{cam.name}", cam.depth_topic)):
            if topic is None:
                continue
            ordinals = streams[topic].ordinals[al.frame_index[key]]
            per: dict[int, list[int]] = {}
            for row, o in enumerate(ordinals.tolist()):
                per.setdefault(o, []).append(row)
            out[topic] = per
    return out


def _explicit(sel: Selection) -> dict[str, Any]:
    """The first episode's resolved topics, imposed on the others."""
    depth = {c.depth_topic: c.name for c in sel.cameras if c.depth_topic}
    return {"cameras": {c.topic: c.name for c in sel.cameras}, "depth": depth, "no_depth": not depth,
            "state": sel.state, "command": sel.command, "auto_command": False}


def ingest(sources: Sequence[str | Path], out: str | Path, config: IngestConfig | None = None, *,
           overwrite: bool = False, progress: ProgressFactory = null_progress,
           command: str | None = None) -> dict[str, Any]:
    """Ingest recordings into a dataset at ``out``; returns the summary (also in the manifest).

    Raises LossyResult (after writing) when --salvage had to cut a recording short.
    """
    cfg = config or IngestConfig()
    cfg.validate()
    srcs = resolve_sources(sources)
    out = Path(out)
    outcomes: list[EpisodeOutcome] = []
    # the recordings (and their video sidecar folders); ``out`` may lie in a folder of them
    inputs = [*(s.path for s in srcs), *(s.path.with_suffix("") for s in srcs
                                                if s.path.with_suffix("").is_dir())]
    with atomic_directory(out, overwrite, inputs=inputs, folders=sources) as tmp:
        ctx = _Context(cfg, tmp, progress)
        for src in srcs:
            outcomes.append(ctx.episode(src))
        if ctx.writer is None or not ctx.writer.episodes:
            reasons = "; ".join(f"{o.source.path}: {o.skipped}" for o in outcomes)
            raise InputError(f"no episode produced frames ({reasons})")
        summary = summarise(outcomes, ctx.selection_topics, cfg)
        ctx.writer.close(options=dataclasses.asdict(cfg),
                         provenance=provenance(command, {f"source_{i}": s.path for i, s in enumerate(srcs)},
                                               hash_inputs=False),
                         **summary)
    summary = {"dataset": str(out), "num_episodes": len(ctx.writer.episodes),
               "num_frames": sum(e.length for e in ctx.writer.episodes), **summary}
    lossy = [o for o in outcomes if o.truncation]
    if lossy:
        raise LossyResult(f"{len(lossy)} recording(s) were truncated and only their readable prefix was "
                          f"ingested: {', '.join(str(o.source.path) for o in lossy)}", path=out, result=summary)
    return summary


class _Context:
    """State shared across the episodes of one ingest."""

    def __init__(self, cfg: IngestConfig, tmp: Path, progress: ProgressFactory):
        self.cfg, self.tmp, self.progress = cfg, tmp, progress
        self.writer: DatasetWriter | None = None
        self.selection: Selection | None = None
        self.specs: list[CameraSpec] = []
        self.joint_names: list[str] | None = None
        self.selection_topics: dict[str, Any] = {}

    def _select(self, rec: Recording) -> Selection:
        cfg = self.cfg
        if self.selection is None:
            sel = select_topics(rec, cameras=cfg.cameras, depth=cfg.depth, no_depth=cfg.no_depth,
                                state=cfg.state, command=cfg.command)
            self.selection, self.specs = sel, _camera_specs(sel, cfg)
            self.selection_topics = {"cameras": {c.name: c.topic for c in sel.cameras},
                                     "depth": {c.name: c.depth_topic for c in sel.cameras if c.depth_topic},
                                     "state": sel.state, "command": sel.command}
            return sel
        sel = select_topics(rec, **_explicit(self.selection))
        for cam, spec, stored in zip(sel.cameras, self.specs, _camera_specs(sel, cfg)):
            p = sel.probes[cam.topic]
            if (stored.height, stored.width) != (spec.height, spec.width):
                raise EpisodeUnusable(f"camera {cam.name} is {p.width}x{p.height} here but "
                                      f"{spec.source_width}x{spec.source_height} in the first recording; "
                                      f"pass --size S to store every episode at S x S", path=rec.path)
        return sel

    def episode(self, src: Source) -> EpisodeOutcome:
        cfg = self.cfg
        with src.open(salvage=cfg.salvage) as rec:
            hasher = _Hasher(rec.files)
            try:
                try:
                    outcome = self._episode(src, rec, hasher)
                except EpisodeUnusable as e:
                    outcome = EpisodeOutcome(src, rec.truncation, {}).skip(e.reason)
            finally:
                _, files = hasher.result()
            outcome.files = files
            return outcome

    def _episode(self, src: Source, rec: Recording, hasher: _Hasher) -> EpisodeOutcome:
        cfg = self.cfg
        sel = self._select(rec)
        total = 2 * max(rec.size_bytes, 1)
        with self.progress(src.name, total=total, unit="B") as task:
            done = [0]

            def advance(base: int) -> Any:
                def cb(nbytes: int) -> None:
                    pos = base + nbytes
                    if pos > done[0]:
                        task.advance(pos - done[0])
                        done[0] = pos
                return cb

            try:
                streams = scan(rec, sel.topics, time_source=cfg.time_source,
                               fail_on_nan=cfg.fail_on_nan, on_progress=advance(0))
            except OverflowError as e:  # a stamp or log time beyond int64 nanoseconds
                raise InputError(f"a message time does not fit in int64 nanoseconds ({e}); the "
                                 f"recording's clock is corrupt: try --time-source log or header",
                                 path=rec.path) from None
            state = streams[sel.state]
            outcome = EpisodeOutcome(src, rec.truncation, streams)
            if len(state.times) == 0:
                return outcome.skip(_no_states_reason(rec, state))
            repeated = sorted({n for n in state.names or [] if (state.names or []).count(n) > 1})
            if repeated:
                return outcome.skip(f"{sel.state} names the joint(s) {', '.join(repeated)} more than "
                                    f"once; one of each would be lost (fix the publisher's names)")
            names = self.joint_names or list(state.names or [])
            check_span([streams[t].times for t in sel.topics if t != sel.command], cfg.hz, rec.path)
            al = align(_align_input(sel, streams, cfg, names, rec), cfg.hz, state_sync=cfg.state_sync,
                       min_motion=cfg.min_motion)
            al = _drop_nonfinite(al, cfg, rec)
            outcome.alignment = al
            if len(al.ticks) == 0:
                return outcome.skip("the streams do not overlap in time")
            if len(al.kept) < cfg.skip + 1:
                return outcome.skip(f"too short for --skip {cfg.skip}: {len(al.kept)} frame(s) kept, "
                                    f"needs at least {cfg.skip + 1}")
            if self.writer is None:
                self.joint_names = names
                self.writer = DatasetWriter(self.tmp, self.specs, names, skip=cfg.skip, hz=cfg.hz,
                                            has_commands=sel.command is not None)
            slots = _slots(sel, self.specs, rec)
            digest, _ = hasher.result()
            self.writer.begin_episode(src.name, source=str(src.path), sha256=digest, metadata=rec.metadata())
            writer = self.writer

            def flush(rows: np.ndarray, stacks: dict[str, np.ndarray]) -> None:
                writer.append(
                    images={k.split(":", 1)[1]: v for k, v in stacks.items() if k.startswith("image:")},
                    depth={k.split(":", 1)[1]: v for k, v in stacks.items() if k.startswith("depth:")} or None,
                    states=al.states[rows], timestamps=al.ticks[al.kept[rows]], tick_index=al.kept[rows],
                    commands=None if al.commands is None else al.commands[rows])
                outcome.rows_written += len(rows)

            assembler = RowAssembler(len(al.kept), [s.key for s in slots.values()], flush, self.tmp)
            workers = cfg.workers or min(4, os.cpu_count() or 1)
            try:
                outcome.corrupt = decode_frames(rec, slots, _needs(sel, streams, al), assembler,
                                                workers=workers, on_progress=advance(rec.size_bytes))
            except EpisodeUnusable as e:  # found in pass 2 (an image changed size): take it back
                _discard_episode(writer)
                spill = getattr(assembler, "_spill", None)
                if spill is not None:
                    os.close(spill)
                    assembler._spill = None  # noqa: SLF001
                outcome.rows_written = 0
                task.advance(total - done[0])
                return outcome.skip(e.reason)
            task.advance(total - done[0])
            info = writer.end_episode(stats=episode_stats(outcome, cfg))
            if info.length == 0:
                return outcome.skip("no frame of the kept ticks could be decoded")
            outcome.info = info
        return outcome
