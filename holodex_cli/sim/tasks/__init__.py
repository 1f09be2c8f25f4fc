"""Task registry, keyed by name."""

from __future__ import annotations

from holodex_cli.errors import UsageError
from holodex_cli.sim.tasks.base import EpisodeSetup, Task

_FACTORIES = {
    "can-spin": ("holodex_cli.sim.tasks.can_spin", "CanSpinTask"),
    "rotate": ("holodex_cli.sim.tasks.rotate", "RotateTask"),
    "spin": ("holodex_cli.sim.tasks.spin", "SpinTask"),
    "touch": ("holodex_cli.sim.tasks.touch", "TouchTask"),
}


def task_names() -> list[str]:
    return sorted(_FACTORIES)


def get_task(name: str) -> Task:
    if name not in _FACTORIES:
        raise UsageError(f"unknown task {name!r}; tasks: {', '.join(task_names())}")
    import importlib

    module, cls = _FACTORIES[name]
    return getattr(importlib.import_module(module), cls)()


__all__ = ["EpisodeSetup", "Task", "get_task", "task_names"]
