"""A tiny progress interface so library code can report progress without importing rich.

Library functions take ``progress: ProgressFactory = null_progress``; the CLI passes a factory
that draws rich progress bars on stderr. Also the pure arithmetic behind the bars: the rate in
words (``rate_text``: "2.5 step/s", or "41 s/cell" for slow units) and an ETA for work whose
units cost different amounts (``KindClock``: the sweep's cells, its encoder trainings).
"""

from __future__ import annotations

import contextlib
import statistics
import time
from collections import Counter, defaultdict
from typing import Any, Callable, ContextManager, Iterator, Mapping, Protocol, Sequence


class ProgressTask(Protocol):
    def advance(self, amount: float = 1, **fields: Any) -> None:
        """Move forward by ``amount`` units; ``fields`` (e.g. loss=0.3) are shown beside the bar."""

    def set_total(self, total: float | None) -> None: ...

    # Optional (call through ``set_eta``): the seconds left as the caller knows them better
    # than units / rate does (units of unequal cost); None goes back to the bar's own estimate.
    # def set_eta(self, seconds: float | None) -> None: ...


ProgressFactory = Callable[..., ContextManager[ProgressTask]]
"""``progress(description, total=None, unit="it")`` -> context manager yielding a task."""


class _NullTask:
    def advance(self, amount: float = 1, **fields: Any) -> None:
        pass

    def set_total(self, total: float | None) -> None:
        pass

    def set_eta(self, seconds: float | None) -> None:
        pass


@contextlib.contextmanager
def null_progress(description: str = "", total: float | None = None,
                  unit: str = "it") -> Iterator[ProgressTask]:
    yield _NullTask()


def set_eta(task: Any, seconds: float | None) -> None:
    """Give ``task`` its ETA, if its kind of bar can show one (a caller's own task may not)."""
    setter = getattr(task, "set_eta", None)
    if setter is not None:
        setter(seconds)


def renamed(progress: ProgressFactory, description: str) -> ProgressFactory:
    """``progress`` with every task it opens named ``description`` (a stage of a bigger run)."""
    def factory(_description: str = "", total: float | None = None, unit: str = "it"):
        return progress(description, total=total, unit=unit)

    return factory


def rate_text(per_second: float | None, unit: str) -> str:
    """A rate as a reader wants it: units per second when at least one a second ("2.5 step/s"),
    else seconds per unit ("41 s/cell"), so a slow run never reads "0.0 cell/s"."""
    if not per_second or per_second <= 0:
        return ""
    if per_second >= 1:
        return f"{per_second:.1f} {unit}/s"
    seconds = 1 / per_second
    return f"{seconds:.1f} s/{unit}" if seconds < 10 else f"{seconds:.0f} s/{unit}"


def remaining_seconds(finished: Mapping[str, Sequence[float]], remaining: Mapping[str, int],
                      setup_kinds: Sequence[str] = ()) -> float | None:
    """Seconds left for ``remaining[kind]`` more units of each kind, from the mean of the
    finished units of that kind (``finished[kind]``: their durations, s).

    A kind none of whose units has finished yet is estimated from the mean of every finished
    unit of its class: setups (``setup_kinds``: an encoder training, an embedding pass: costs
    that the units after them do not repeat) from the finished setups, the others from the
    finished non-setup units. A class with nothing finished makes the ETA unknown (None).
    Zero when nothing remains."""
    left = {k: n for k, n in remaining.items() if n > 0}
    if not left:
        return 0.0

    def pooled(setups: bool) -> float | None:
        ds = [d for k, v in finished.items() if (k in setup_kinds) == setups for d in v]
        return statistics.fmean(ds) if ds else None

    fallback = {True: pooled(True), False: pooled(False)}
    total = 0.0
    for kind, n in left.items():
        durations = finished.get(kind) or ()
        mean = statistics.fmean(durations) if durations else fallback[kind in setup_kinds]
        if mean is None:
            return None
        total += n * mean
    return total


class KindClock:
    """Times a run of units of several kinds (``lap(kind)``: one unit of ``kind`` ended now,
    timed since the last lap) and estimates what is left (``eta()``, ``remaining_seconds``)."""

    def __init__(self, remaining: Mapping[str, int], setup_kinds: Sequence[str] = (),
                 clock: Callable[[], float] = time.monotonic):
        self.remaining: Counter[str] = Counter(remaining)
        self.setup_kinds = tuple(setup_kinds)
        self.finished: dict[str, list[float]] = defaultdict(list)
        self._clock = clock
        self._last = clock()

    def lap(self, kind: str) -> float:
        now = self._clock()
        took, self._last = now - self._last, now
        self.finished[kind].append(took)
        if self.remaining[kind] > 0:
            self.remaining[kind] -= 1
        return took

    def skip(self, kind: str) -> None:
        """One unit of ``kind`` will not run after all (its work was found done): not timed."""
        if self.remaining[kind] > 0:
            self.remaining[kind] -= 1
        self._last = self._clock()

    def eta(self) -> float | None:
        return remaining_seconds(self.finished, self.remaining, self.setup_kinds)
