"""What ingest reports: per-episode stats (EpisodeInfo.stats) and the manifest's summary fields
(sources with sha256, topics, rates, counts, dropped ticks and why, frame ages)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from holodex_cli.io.align import Alignment, median_interval
from holodex_cli.io.recording import Truncation
from holodex_cli.io.scan import Stream
from holodex_cli.io.sources import Source

if TYPE_CHECKING:
    from holodex_cli.io.dataset import EpisodeInfo
    from holodex_cli.io.ingest_config import IngestConfig


@dataclass
class EpisodeOutcome:
    source: Source
    truncation: Truncation | None
    streams: dict[str, Stream]
    alignment: Alignment | None = None
    skipped: str | None = None
    corrupt: dict[str, int] = field(default_factory=dict)
    rows_written: int = 0
    info: "EpisodeInfo | None" = None
    files: list[dict[str, str]] = field(default_factory=list)
    clock_warnings: dict[str, str] = field(default_factory=dict)  # topic -> what was out of line in time

    def skip(self, reason: str) -> "EpisodeOutcome":
        self.skipped = reason
        return self


def age_stats(ages_ns: np.ndarray) -> dict[str, float]:
    """Frame age (tick time - frame time) summary in milliseconds."""
    if len(ages_ns) == 0:
        return {}
    ms = np.asarray(ages_ns, np.float64) / 1e6
    return {"mean": round(float(ms.mean()), 3), "median": round(float(np.median(ms)), 3),
            "p95": round(float(np.percentile(ms, 95)), 3), "max": round(float(ms.max()), 3)}


def _rate(stream: Stream) -> float | None:
    step = median_interval(stream.times)
    return round(1e9 / step, 3) if step else None


def episode_stats(o: EpisodeOutcome, cfg: "IngestConfig") -> dict[str, Any]:
    al = o.alignment
    stats: dict[str, Any] = {
        "messages": {t: s.count for t, s in o.streams.items()},
        "rates_hz": {t: _rate(s) for t, s in o.streams.items()},
        "time_source": {t: s.time_source for t, s in o.streams.items()},
        "out_of_order": {t: s.sorted.out_of_order for t, s in o.streams.items() if s.sorted.out_of_order},
        "duplicates": {t: s.sorted.duplicates for t, s in o.streams.items() if s.sorted.duplicates},
        "nonfinite_states": sum(s.nonfinite for s in o.streams.values()),
        "malformed_states": sum(s.malformed for s in o.streams.values()),
        "truncated": o.truncation.describe() if o.truncation else None,
        "dropped_messages": dropped_messages(o.streams.values()),
        "clock": dict(o.clock_warnings),
    }
    if al is not None:
        dropped = dict(al.dropped)
        for why, n in o.corrupt.items():  # "corrupt image:cam_1", "odd-sized image:cam_1"
            dropped[why] = n
        stats.update({
            "ticks": int(len(al.ticks)),
            "kept": int(o.rows_written),
            "dropped": dropped,
            "filtered_min_motion": al.filtered_min_motion,
            "span_ns": [int(al.ticks[0]), int(al.ticks[-1])] if len(al.ticks) else None,
            "frame_age_ms": {slot: age_stats(a) for slot, a in al.frame_age_ns.items()},
        })
    return stats


def dropped_messages(streams: Any) -> dict[str, int]:
    """Messages set aside before alignment, by reason and topic (``align.clock_faults``)."""
    out: dict[str, int] = {}
    for s in streams:
        for why, n in (("back-dated", s.backdated), ("after a clock reset", s.after_reset)):
            if n:
                out[f"{why} {s.topic}"] = int(n)
    return out


def _merge_counts(dicts: list[dict[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for d in dicts:
        for k, v in d.items():
            out[k] = out.get(k, 0) + int(v)
    return out


def summarise(outcomes: list[EpisodeOutcome], topics: dict[str, Any], cfg: "IngestConfig") -> dict[str, Any]:
    """The manifest's summary fields (and the --json document's)."""
    written = [o for o in outcomes if o.info is not None]
    stats = [o.info.stats for o in written]  # type: ignore[union-attr]
    ages: dict[str, list[np.ndarray]] = {}
    for o in written:
        for slot, a in o.alignment.frame_age_ns.items():  # type: ignore[union-attr]
            ages.setdefault(slot, []).append(a)
    rates: dict[str, list[float]] = {}
    for o in outcomes:
        for t, s in o.streams.items():
            r = _rate(s)
            if r:
                rates.setdefault(t, []).append(r)
    sources = [{"path": str(o.source.path), "format": o.source.kind, "files": o.files,
                "episode": o.info.name if o.info else None,
                "status": "ingested" if o.info else f"skipped: {o.skipped}",
                "truncated": o.truncation.describe() if o.truncation else None} for o in outcomes]
    return {
        "sources": sources,
        "topics": topics,
        "rates_hz": {t: round(float(np.median(v)), 3) for t, v in rates.items()},
        "counts": {
            "ticks": sum(s.get("ticks", 0) for s in stats),
            "kept": sum(s.get("kept", 0) for s in stats),
            "filtered_min_motion": sum(s.get("filtered_min_motion", 0) for s in stats),
            "nonfinite_states": sum(s.get("nonfinite_states", 0) for s in stats),
            "messages": _merge_counts([s["messages"] for s in stats]),
        },
        "dropped_ticks": _merge_counts([s.get("dropped", {}) for s in stats]),
        "dropped_messages": _merge_counts([s.get("dropped_messages", {}) for s in stats]),
        "frame_age_ms": {slot: age_stats(np.concatenate(v)) for slot, v in ages.items()},
        "skipped_episodes": [{"source": str(o.source.path), "reason": o.skipped}
                             for o in outcomes if o.skipped],
        "truncated": [str(o.source.path) for o in outcomes if o.truncation],
    }
