"""What every group of a sweep shares: dataset tables, splits, scales, counters and timers."""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np

from holodex_cli.vinn_core import metrics
from holodex_cli.ablation.config import SweepConfig
from holodex_cli.ablation.protocol import Split, action_targets
from holodex_cli.ablation.store import SweepStore
from holodex_cli.progress import KindClock, ProgressFactory, null_progress


@dataclass
class SeedData:
    """One seed's split with its derived tables (computed once, used by every cell)."""

    split: Split
    train_rows: np.ndarray
    val_rows: np.ndarray
    val_targets: np.ndarray  # (Q, D) s_{t+k} - s_t of the held-out frames
    scale: metrics.ActionScale  # per-dimension std of the training actions


@dataclass
class SweepContext:
    dataset: Any
    dataset_path: Any
    config: SweepConfig
    store: SweepStore
    cameras: list[str]
    sizes: list[tuple[int, str]]
    seeds: dict[int, SeedData]
    sim_task: str | None
    progress: ProgressFactory = null_progress
    clock: KindClock = field(default_factory=lambda: KindClock({}))  # the sweep's ETA
    states: np.ndarray = field(default=None)  # type: ignore[assignment]
    next_index: np.ndarray = field(default=None)  # type: ignore[assignment]
    counters: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    timings: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    def __post_init__(self) -> None:
        self.states = np.asarray(self.dataset.states, dtype=np.float32)
        self.next_index = np.asarray(self.dataset.next_indices())

    @contextlib.contextmanager
    def timed(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] += time.perf_counter() - t0

    @property
    def largest_size(self) -> int:
        return max(d for d, _ in self.sizes)

    @property
    def first_seed(self) -> int:
        return min(self.seeds)


def make_seed_data(dataset: Any, split: Split, states: np.ndarray,
                   next_index: np.ndarray) -> SeedData:
    train_rows = dataset.rows(sorted(split.train))
    val_rows = dataset.rows(split.val)
    return SeedData(split=split, train_rows=train_rows, val_rows=val_rows,
                    val_targets=action_targets(states, next_index, val_rows),
                    scale=metrics.ActionScale.from_actions(
                        action_targets(states, next_index, train_rows)))
