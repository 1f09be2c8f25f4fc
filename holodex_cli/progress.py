"""A tiny progress interface so library code can report progress without importing rich.

Library functions take ``progress: ProgressFactory = null_progress``; the CLI passes a factory
that draws rich progress bars on stderr.
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable, ContextManager, Iterator, Protocol


class ProgressTask(Protocol):
    def advance(self, amount: float = 1, **fields: Any) -> None:
        """Move forward by ``amount`` units; ``fields`` (e.g. loss=0.3) are shown beside the bar."""

    def set_total(self, total: float | None) -> None: ...


ProgressFactory = Callable[..., ContextManager[ProgressTask]]
"""``progress(description, total=None, unit="it")`` -> context manager yielding a task."""


class _NullTask:
    def advance(self, amount: float = 1, **fields: Any) -> None:
        pass

    def set_total(self, total: float | None) -> None:
        pass


@contextlib.contextmanager
def null_progress(description: str = "", total: float | None = None,
                  unit: str = "it") -> Iterator[ProgressTask]:
    yield _NullTask()
