"""Parameterised task objects (shape, size, colour) and the train / unseen catalogues.

Each task keeps a catalogue of named objects split into ``train`` (used for recording demos)
and ``unseen`` (held out, for the "new objects" column of a success table). ``--objects``
takes ``train``, ``unseen``, ``all`` or a comma-separated list of names.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Sequence

from holodex_cli.errors import UsageError


@dataclass(frozen=True)
class ObjectSpec:
    """One object: ``shape`` is task-specific (e.g. ``bar``, ``sphere``); sizes in metres."""

    name: str
    shape: str
    size: tuple[float, ...]
    rgba: tuple[float, float, float, float]
    split: str = "train"  # "train" or "unseen"
    extra: dict = field(default_factory=dict, compare=False, hash=False)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @staticmethod
    def from_json(text: str) -> "ObjectSpec":
        d = json.loads(text)
        return ObjectSpec(name=d["name"], shape=d["shape"], size=tuple(d["size"]),
                          rgba=tuple(d["rgba"]), split=d.get("split", "train"),
                          extra=d.get("extra", {}))

    @property
    def rgba_text(self) -> str:
        return " ".join(f"{v:.3g}" for v in self.rgba)


def select_objects(catalogue: Sequence[ObjectSpec], selection: str | Sequence[str] | None,
                   task: str) -> list[ObjectSpec]:
    """Resolve ``train`` / ``unseen`` / ``all`` / ``name,name`` against a task's catalogue."""
    if selection is None:
        selection = "train"
    names = [s.strip() for s in (selection.split(",") if isinstance(selection, str) else selection)
             if s.strip()]
    if not names:
        raise UsageError(f"`objects` is empty; use train, unseen, all or names from task {task!r}: "
                         + ", ".join(o.name for o in catalogue))
    by_name = {o.name: o for o in catalogue}
    chosen: list[ObjectSpec] = []
    for n in names:
        if n in ("train", "unseen"):
            chosen += [o for o in catalogue if o.split == n]
        elif n == "all":
            chosen += list(catalogue)
        elif n in by_name:
            chosen.append(by_name[n])
        else:
            raise UsageError(f"task {task!r} has no object {n!r}; objects: "
                             + ", ".join(f"{o.name} ({o.split})" for o in catalogue)
                             + "; or use train, unseen, all")
    unique: list[ObjectSpec] = []
    for o in chosen:
        if o not in unique:
            unique.append(o)
    return unique
