"""``holodex ingest``: recordings -> an aligned, filtered dataset (see holodex_cli.io.dataset).

Each recording becomes one episode (``holodex_cli.io.ingest_episode``), from the streams that
the first recording fixes (``holodex_cli.io.ingest_selection``). An unusable recording is
skipped and reported in the manifest, the others kept; only when none is usable is it an error.
Everything is written inside an atomic directory, so a failed or killed ingest leaves no
partial dataset.
"""

from __future__ import annotations

import dataclasses
import hashlib
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Sequence

from holodex_cli.artifacts import atomic_directory, provenance, sha256_file
from holodex_cli.errors import InputError, LossyResult
from holodex_cli.io.dataset import CameraSpec, DatasetWriter
from holodex_cli.io.ingest_config import EpisodeUnusable, IngestConfig
from holodex_cli.io.ingest_episode import OnProgress, read_episode, write_episode
from holodex_cli.io.ingest_selection import select_first, select_later, selection_topics
from holodex_cli.io.ingest_stats import EpisodeOutcome, summarise
from holodex_cli.io.recording import Recording
from holodex_cli.io.sources import Source, resolve_sources
from holodex_cli.io.topics import Selection
from holodex_cli.progress import ProgressFactory, null_progress

__all__ = ["EpisodeUnusable", "IngestConfig", "ingest"]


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


class _Context:
    """State shared across the episodes of one ingest: the streams and joints the first
    recording fixed, and the dataset writer (made by the first usable episode)."""

    def __init__(self, cfg: IngestConfig, tmp: Path, progress: ProgressFactory):
        self.cfg, self.tmp, self.progress = cfg, tmp, progress
        self.writer: DatasetWriter | None = None
        self.selection: Selection | None = None
        self.specs: list[CameraSpec] = []
        self.joint_names: list[str] | None = None
        self.selection_topics: dict[str, Any] = {}

    def _select(self, rec: Recording) -> Selection:
        if self.selection is None:
            self.selection, self.specs = select_first(rec, self.cfg)
            self.selection_topics = selection_topics(self.selection)
            return self.selection
        return select_later(rec, self.selection, self.specs, self.cfg)

    def episode(self, src: Source) -> EpisodeOutcome:
        cfg = self.cfg
        with src.open(salvage=cfg.salvage, video=cfg.video, scratch=self.tmp) as rec:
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
        total = 2 * max(rec.size_bytes, 1)  # two passes over the file
        with self.progress(src.name, total=total, unit="B") as task:
            done = [0]

            def advance(base: int) -> OnProgress:
                def cb(nbytes: int) -> None:
                    pos = base + nbytes
                    if pos > done[0]:
                        task.advance(pos - done[0])
                        done[0] = pos
                return cb

            outcome, names = read_episode(src, rec, sel, cfg, self.joint_names, advance(0))
            if outcome.skipped:
                return outcome
            if self.writer is None:
                self.joint_names = names
                self.writer = DatasetWriter(self.tmp, self.specs, names, skip=cfg.skip, hz=cfg.hz,
                                            has_commands=sel.command is not None)
            digest, _ = hasher.result()
            outcome = write_episode(outcome, rec, sel, self.specs, self.writer, cfg, sha256=digest,
                                    scratch=self.tmp, on_progress=advance(rec.size_bytes))
            task.advance(total - done[0])
        return outcome
