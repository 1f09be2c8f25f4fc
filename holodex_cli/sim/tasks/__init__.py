"""Task registry, keyed by name: a lazy name -> "module:class" map.

Adding a task is one module here (a :class:`Task` subclass) plus one line in ``_FACTORIES``;
``holodex sim record`` / ``sim eval`` accept it and list it in their help. Importing this
package imports no task module (nor numpy): a task's module is imported when it is asked for.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from holodex_cli.errors import UsageError
from holodex_cli.registry import load

if TYPE_CHECKING:
    from holodex_cli.sim.tasks.base import Task

_FACTORIES = {
    "can-spin": "holodex_cli.sim.tasks.can_spin:CanSpinTask",
    "rotate": "holodex_cli.sim.tasks.rotate:RotateTask",
    "spin": "holodex_cli.sim.tasks.spin:SpinTask",
    "touch": "holodex_cli.sim.tasks.touch:TouchTask",
}


def task_names() -> list[str]:
    return sorted(_FACTORIES)


def get_task(name: str) -> "Task":
    if name not in _FACTORIES:
        raise UsageError(f"unknown task {name!r}; tasks: {', '.join(task_names())}")
    return load(_FACTORIES[name])()


def __getattr__(name: str) -> Any:
    """``Task`` and ``EpisodeSetup`` (from ``base``), imported when asked for."""
    if name in ("EpisodeSetup", "Task"):
        from holodex_cli.sim.tasks import base

        return getattr(base, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["EpisodeSetup", "Task", "get_task", "task_names"]
