"""A tick-by-tick trace of scored episodes: what the policy picked and did, against the object's
privileged pose.

JSON Lines, one line per control tick (``"tick"``) and one per episode's end (``"end"``), in
order. A tick holds the live object pose (``sim.privileged``: the pose a policy never sees), the
robot state's and the action's size, the neighbour the policy acted on (``explain()[0]``: its
demo, frame and distances) and, for a policy built from a sim recording, how far that demo
frame's object pose was from the live one. This is how the failures in the README's Results were
traced (an object pushed away from where any demo held it, then dropped or tipped over), and what
the original authors did with their retrieval strips.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from holodex_cli.errors import UsageError
from holodex_cli.manifests import atomic_file, to_jsonable


def _rounded(values: Mapping[str, Any], digits: int = 5) -> dict[str, Any]:
    """Floats rounded (a trace is for reading), integers and everything else as they are."""
    return {k: round(float(v), digits) if isinstance(v, (float, np.floating)) else v
            for k, v in values.items()}


class EpisodeTrace:
    """Collects the ticks of every episode, then writes them at once (atomically)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.suffix.lower() != ".jsonl":
            raise UsageError(f"`trace` must name a .jsonl file, got {self.path}")
        self._lines: list[str] = []

    def tick(self, episode: int, time_s: float, action: np.ndarray, pose: Mapping[str, float],
             explain: list[dict[str, Any]], error: Mapping[str, float] | None) -> None:
        a = np.asarray(action, dtype=np.float64)
        self._add({"type": "tick", "episode": int(episode), "t": round(float(time_s), 3),
                   "pose": _rounded(pose), "action_norm": round(float(np.linalg.norm(a)), 4),
                   "action_max": round(float(np.abs(a).max()) if a.size else 0.0, 4),
                   "neighbour": _rounded(explain[0]) if explain else None,
                   "retrieval_error": _rounded(error, 2) if error else None})

    def end(self, outcome: Any) -> None:
        self._add({"type": "end", **to_jsonable(outcome)})

    def _add(self, record: dict[str, Any]) -> None:
        self._lines.append(json.dumps(to_jsonable(record)))

    def write(self) -> Path:
        with atomic_file(self.path, "w") as f:
            f.write("\n".join(self._lines) + ("\n" if self._lines else ""))
        return self.path

