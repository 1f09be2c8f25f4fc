"""run_ahead: an iterator produced in a thread of its own, a bounded queue ahead."""

import threading
import time

import pytest

from holodex_cli.io.run_ahead import run_ahead


def _threads(name):
    return [t for t in threading.enumerate() if t.name == name and t.is_alive()]


def test_the_items_come_in_order_and_the_thread_ends():
    assert list(run_ahead(lambda: iter(range(100)), depth=3, name="ra-order")) == list(range(100))
    assert _threads("ra-order") == []


def test_an_error_in_the_producer_is_raised_in_the_consumer():
    def items():
        yield 1
        raise ValueError("frame 2 is damaged")

    it = run_ahead(items, name="ra-error")
    assert next(it) == 1
    with pytest.raises(ValueError, match="^frame 2 is damaged$"):
        next(it)
    assert _threads("ra-error") == []


def test_the_producer_runs_at_most_depth_ahead_and_stops_when_the_consumer_does():
    made, closed = [], []

    def items():
        try:
            for i in range(10_000):
                made.append(i)
                yield i
        finally:
            closed.append(True)

    it = run_ahead(items, depth=4, name="ra-stop")
    assert next(it) == 0
    time.sleep(0.3)
    assert len(made) <= 1 + 4 + 1  # the one taken, the queue, the one waiting to be put
    it.close()
    assert closed == [True] and _threads("ra-stop") == []
    assert len(made) <= 6


def test_an_exception_in_the_consumer_stops_the_producer():
    def forever():
        i = 0
        while True:
            yield i
            i += 1

    with pytest.raises(KeyboardInterrupt):
        for i in run_ahead(forever, depth=2, name="ra-interrupt"):
            if i == 5:
                raise KeyboardInterrupt
    assert _threads("ra-interrupt") == []
