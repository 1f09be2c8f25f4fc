"""Run an iterator in a thread of its own, a bounded queue ahead of its consumer.

Video streams decode one per thread this way (FFmpeg's decoders release the GIL): three
cameras' MP4s decoded side by side, one decoder thread each, took 1.41-1.63 s where one after
another with FFmpeg's frame threads took 2.30-2.46 s on 2 cores (a throwaway script), and the
whole video ingest went from 0.90x to 0.65x the baseline's wall time (bench/bench_video_ingest.py,
docs/benchmarks.md).
"""

from __future__ import annotations

import queue
import threading
from typing import Callable, Iterator, TypeVar

T = TypeVar("T")
_ITEM, _END, _ERROR = 0, 1, 2


def run_ahead(make: Callable[[], Iterator[T]], *, depth: int = 8, name: str = "holodex-run-ahead"
              ) -> Iterator[T]:
    """The items of ``make()``, produced in a daemon thread at most ``depth`` items ahead.

    An exception in the thread is raised here, in the consumer. Closing this generator (or an
    exception in the consumer, e.g. an interrupt) stops the thread and waits for it, so nothing
    runs on after the consumer has gone.
    """
    q: queue.Queue = queue.Queue(maxsize=max(1, int(depth)))
    stop = threading.Event()

    def put(entry: tuple) -> bool:
        while not stop.is_set():
            try:
                q.put(entry, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            it = make()
            try:
                for item in it:
                    if not put((_ITEM, item)):
                        return
            finally:
                close = getattr(it, "close", None)
                if close is not None:
                    close()
            put((_END, None))
        except BaseException as e:  # noqa: BLE001 - handed to the consumer, raised there
            put((_ERROR, e))

    thread = threading.Thread(target=work, name=name, daemon=True)
    thread.start()
    try:
        while True:
            kind, value = q.get()
            if kind == _ITEM:
                yield value
            elif kind == _END:
                return
            else:
                raise value
    finally:
        stop.set()
        thread.join()
