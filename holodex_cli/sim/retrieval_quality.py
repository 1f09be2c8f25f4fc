"""How good a policy's retrievals are, measured against the object's privileged pose.

At every control tick of a scored episode, the demo frame a retrieval policy acted on (its
``explain()[0]["dataset_row"]``) is looked up in the dataset the policy was built from; the pose
the object had in that demo frame (``sim.privileged``) is compared with the live episode's
pose. The same figure for the best frame in the policy's database (the oracle: the smallest
error any retrieval could have had) is reported beside it, so that "the encoder retrieves the
wrong demo" and "no demo is close enough" read apart.

Figures, per result: medians over episodes of the first tick's error (the decision made before
anything moved) and of each episode's mean error over its ticks, for the policy and the oracle.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from holodex_cli.sim import privileged


def dataset_path_of(policy) -> str | None:
    """The dataset a bundle's index was built from, as its manifest records it."""
    manifest = getattr(getattr(policy, "bundle", None), "manifest", None) or {}
    path = ((manifest.get("source") or {}).get("dataset") or {}).get("path")
    return str(path) if path else None


class RetrievalProbe:
    """Per-tick retrieval errors of one policy over one task's episodes."""

    def __init__(self, task, dataset, rows: Sequence[int] | None = None):
        self.task = task
        self.poses = privileged.dataset_poses(dataset)
        self.objects = privileged.dataset_objects(dataset)
        rows = np.arange(dataset.num_frames) if rows is None else np.asarray(rows, np.int64)
        self.rows = np.array([r for r in rows if self.poses[r] is not None], dtype=np.int64)
        # the database's poses as one array per key, for one vectorised comparison per tick
        keys = self.poses[self.rows[0]].keys() if len(self.rows) else ()
        self._table = {k: np.array([self.poses[r][k] for r in self.rows]) for k in keys}
        self._table_objects = [self.objects[r] for r in self.rows]
        self._episodes: list[dict[str, Any]] = []
        self._ticks: list[tuple[dict[str, float], dict[str, float]]] = []

    @classmethod
    def for_policy(cls, task, policy, demos: str | Path | None = None) -> "RetrievalProbe | None":
        """A probe when the policy retrieves dataset rows and its dataset has object tracks."""
        path = demos or dataset_path_of(policy)
        if path is None or not Path(path).is_dir():
            return None
        from holodex_cli.io.dataset import Dataset

        try:
            dataset = Dataset.open(path)
        except Exception:  # a moved or rewritten dataset: no diagnostic, not a failed eval
            return None
        tables = getattr(policy, "tables", None)
        rows = tables["dataset_row"] if tables is not None and "dataset_row" in tables else None
        probe = cls(task, dataset, rows)
        return probe if len(probe.rows) else None

    def start_episode(self) -> None:
        self._ticks = []

    def observe(self, live_pose: Mapping[str, float], live_object, explain: list[dict[str, Any]]
                ) -> dict[str, float] | None:
        """Record one tick; returns the acted-on frame's pose error (None: no frame to judge)."""
        row = explain[0].get("dataset_row") if explain else None
        if row is None or self.poses[int(row)] is None:
            return None
        err = self._error(live_pose, live_object, int(row))
        table = privileged.pose_error(self.task, live_pose, self._table, live_object,
                                      self._table_objects)
        i = int(np.argmin(table["cost"]))
        best = {k: float(np.asarray(v)[i]) for k, v in table.items()}
        self._ticks.append((err, best))
        return err

    def end_episode(self) -> None:
        if not self._ticks:
            return
        keys = [k for k in self._ticks[0][0] if k != "cost"]
        self._episodes.append({
            who: {"first_tick": {k: self._ticks[0][i][k] for k in keys},
                  "mean": {k: statistics.fmean(t[i][k] for t in self._ticks) for k in keys}}
            for i, who in enumerate(("policy", "best_demo"))})

    def summary(self) -> dict[str, Any] | None:
        if not self._episodes:
            return None
        out: dict[str, Any] = {"episodes": len(self._episodes), "database_rows": int(len(self.rows))}
        for who in ("policy", "best_demo"):
            out[who] = {when: {k: round(statistics.median(e[who][when][k] for e in self._episodes), 2)
                               for k in self._episodes[0][who][when]}
                        for when in ("first_tick", "mean")}
        return out

    def _error(self, live_pose, live_object, row: int) -> dict[str, float]:
        e = privileged.pose_error(self.task, live_pose, self.poses[row], live_object,
                                  self.objects[row])
        return {k: float(v) for k, v in e.items()}
