"""A progress factory that interrupts a training loop part way, as Ctrl-C would."""

from __future__ import annotations


class Stop(Exception):
    pass


def stop_after(steps: int, prefix: str = "train"):
    """Progress whose bars named ``prefix...`` raise Stop once more than ``steps`` are done."""
    def factory(description: str = "", total=None, unit: str = ""):
        class Bar:
            n = 0

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                return False

            def advance(self, k=1, **_):
                self.n += k
                if description.startswith(prefix) and self.n > steps:
                    raise Stop
        return Bar()
    return factory
