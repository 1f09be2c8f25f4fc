"""The VINN policy type: nearest demo frames by embedding, move towards their future states.

Bundle files: ``index/index.faiss`` and ``tables/{state,next_row,episode,frame,dataset_row,
timestamp}.npy`` (row i = FAISS id i), and ``tables/command.npy`` (the commanded joint targets)
where the dataset recorded them. See ``holodex_cli.vinn_core.retrieval`` for how neighbours are
chosen (state term, recency buffer) and ``holodex_cli.vinn_core.vinn`` for the action rule.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np

from holodex_cli.bundle.format import FIX, BundleError
from holodex_cli.runtime.base import Policy
from holodex_cli.vinn_core.faiss_index import read_index, reconstruct, set_faiss_threads, set_search_params
from holodex_cli.vinn_core.retrieval import NeighbourSearch, Neighbours, VinnOptions, last_rows, next_rows
from holodex_cli.vinn_core.vinn import OPTIONAL_TABLES, TABLES, neighbour_weights, vinn_actions

SEARCH_OPTIONS = ("ef_search", "nprobe")  # recall knobs of hnsw / ivf indices


def load_table(bundle: Any, rel: str) -> np.ndarray:
    """One of a bundle's ``.npy`` tables as plain numbers, never unpickled; a file that holds
    anything else (Python objects, text, a damaged header) is a BundleError naming it."""
    path = bundle.file(rel)
    try:
        table = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        what = ("holds Python objects, which are never unpickled" if "allow_pickle" in str(e)
                else f"cannot be read as a .npy table ({e})")
        raise BundleError(f"{rel} {what}; {FIX}", path=bundle.path) from None
    if not isinstance(table, np.ndarray) or table.dtype.kind not in "biuf":
        raise BundleError(f"{rel} holds {getattr(table, 'dtype', type(table).__name__)} values, not "
                          f"numbers; {FIX}", path=bundle.path)
    return table


class VinnPolicy(Policy):
    policy_type = "vinn"
    option_names = tuple(f.name for f in dataclasses.fields(VinnOptions)) + SEARCH_OPTIONS

    def _configure(self, manifest: dict[str, Any], overrides: dict[str, Any]) -> None:
        v = manifest["vinn"]
        set_faiss_threads(self.runtime.threads)
        self.index = read_index(self.bundle.file(v["index"]))
        self.tables = {name: load_table(self.bundle, v["tables"][name]) for name in TABLES}
        self.tables.update({name: load_table(self.bundle, v["tables"][name])
                            for name in OPTIONAL_TABLES if name in v["tables"]})
        n = self.index.ntotal
        if self.index.d != self.embedding_dim or any(len(t) != n for t in self.tables.values()):
            raise BundleError(f"index ({n} x {self.index.d}) and tables "
                              f"({ {k: len(t) for k, t in self.tables.items()} }) disagree with the "
                              f"encoder's {self.embedding_dim}-d embeddings; re-export",
                              path=self.bundle.path)
        self.tables["state"] = np.ascontiguousarray(self.tables["state"], dtype=np.float32)
        self.last_row = last_rows(self.tables["episode"])
        self._export_k_ahead = int(v["k_ahead"])
        search = {k: overrides.pop(k) for k in SEARCH_OPTIONS if k in overrides}
        set_search_params(self.index, **search)
        base = VinnOptions(**manifest["policy"]["options"])
        self._set_options(base.replace(**overrides))

    def _set_options(self, opts: VinnOptions) -> None:
        if opts.k_ahead is None:
            opts = dataclasses.replace(opts, k_ahead=self._export_k_ahead)
        try:
            self.target_source = opts.target_source("command" in self.tables)
        except ValueError as e:
            raise BundleError(str(e), path=self.bundle.path) from None
        self.vinn_options = opts
        self.targets = self.tables[self.target_source]
        self.next_row = (self.tables["next_row"] if opts.k_ahead == self._export_k_ahead
                         else next_rows(self.tables["episode"], opts.k_ahead))
        self.search = NeighbourSearch(self.index, self.tables["state"], opts,
                                     episode=self.tables["episode"], next_row=self.next_row)
        self._last: list[dict[str, Any]] = []

    def variant(self, **overrides: Any) -> "VinnPolicy":
        """A copy with other VINN options that shares the encoder, index and tables."""
        other = copy.copy(self)
        other._set_options(self.vinn_options.replace(**overrides))
        return other

    def options(self) -> dict[str, Any]:
        return dataclasses.asdict(self.vinn_options)

    @property
    def num_rows(self) -> int:
        return int(self.index.ntotal)

    def neighbours(self, embedding: np.ndarray, state: np.ndarray) -> Neighbours:
        return self.search.search(embedding, state)

    def act_on_embedding(self, embedding: np.ndarray, state: np.ndarray) -> np.ndarray:
        opts = self.vinn_options
        nb = self.search.search(embedding, state)
        w = neighbour_weights(nb.distances[None], opts.weighting, opts.temperature)[0]
        action = vinn_actions(nb.ids[None], w[None], self.tables["state"], self.next_row,
                              current=state[None], mode=opts.mode, last_row=self.last_row,
                              min_step=opts.min_step, targets=self.targets)[0]
        self.search.remember(nb.ids, w)
        t = self.tables
        self._last = [
            {"rank": r, "row": int(i), "episode": int(t["episode"][i]), "frame": int(t["frame"][i]),
             "dataset_row": int(t["dataset_row"][i]), "timestamp": int(t["timestamp"][i]),
             "next_row": int(self.next_row[i]), "distance": float(nb.distances[r]),
             "image_distance": float(nb.image_distances[r]),
             "state_distance": float(nb.state_distances[r]), "weight": float(w[r])}
            for r, i in enumerate(nb.ids)]
        return action

    def explain(self) -> list[dict[str, Any]]:
        """The neighbours behind the last action, best first (row = index row)."""
        return [dict(d) for d in self._last]

    def reset(self) -> None:
        self.search.reset()
        self._last = []

    def stored_embedding(self, row: int) -> np.ndarray:
        """The embedding stored in the index for one row (for self-retrieval checks)."""
        return reconstruct(self.index, row)
