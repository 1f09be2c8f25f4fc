"""The ``state-nn`` reference: VINN with the image embedding replaced by the joint state.

The image policy's default rule (Holo-Dex's) with proprioception as the only input: the nearest dataset
frame t* to the current joint state ``s_t`` (Euclidean over the 16 joints, a FAISS
``IndexFlatL2`` over the dataset's measured states), k = 1 with the image policy's default
recency buffer (the first of the B + 1 nearest that is not among the last B picks), and the action
``a_t = s_{t*+k} - s_t`` with k the dataset's default skip, ``t*+k`` clamped at the end of the
neighbour's own demo (``Dataset.next_indices``), and ``s_{t*+k}`` the commanded joint target
where the dataset has one (the image policy's default ``target``). The search and the buffer are
``holodex_cli.vinn_core.retrieval.NeighbourSearch`` with ``VinnOptions(k=1)`` (so also its
default ``min_step``: frames from which the demo never moves the hand again are passed over,
and the target moves on past pauses); the action
is ``holodex_cli.vinn_core.vinn.vinn_actions``: the same code as the image policy, with the state as
its "embedding". It shows whether images add anything over proprioception.
"""

from __future__ import annotations

from typing import Any, Mapping

import faiss
import numpy as np

from holodex_cli.vinn_core.faiss_index import set_faiss_threads
from holodex_cli.vinn_core.retrieval import NeighbourSearch, VinnOptions, last_rows
from holodex_cli.vinn_core.vinn import neighbour_weights, vinn_actions
from holodex_cli.sim.references import demo_targets, open_demos

HOLODEX_BUFFER = VinnOptions.buffer  # the image policy's default recency buffer


class StateNNPolicy:
    """Nearest demo state -> move towards the state the demo reached k rows later."""

    def __init__(self, demos, *, k_ahead: int | None = None, buffer: int = HOLODEX_BUFFER,
                 threads: int = 1):
        ds = open_demos(demos)
        self.dataset_path = str(ds.path)
        self.name = f"state-nn:{ds.path}"
        self.cameras: list[str] = []  # proprioception only: the loop renders nothing for it
        self.camera_shapes: dict[str, tuple[int, int]] = {}
        self.joint_names = list(ds.joint_names)
        self.rate_hz = float(ds.hz)
        # the joint state is the embedding: no state term on top of it
        self.options = VinnOptions(k=1, weighting="nearest", mode="current",
                                   k_ahead=ds.skip if k_ahead is None else int(k_ahead),
                                   buffer=int(buffer), state_weight=0.0).validate()
        self.states = np.ascontiguousarray(ds.states, dtype=np.float32)
        self.next_row = np.asarray(ds.next_indices(self.options.k_ahead), dtype=np.int64)
        self.episode = np.asarray(ds.episode_index, dtype=np.int64)
        self.last_row = last_rows(self.episode)
        set_faiss_threads(threads)
        index = faiss.IndexFlatL2(self.states.shape[1])
        index.add(self.states)
        self.search = NeighbourSearch(index, self.states, self.options, episode=self.episode,
                                      next_row=self.next_row)
        self.targets = demo_targets(ds, self.options)
        self._last: list[dict[str, Any]] = []

    def reset(self) -> None:
        self.search.reset()
        self._last = []

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray) -> np.ndarray:
        s = np.asarray(state, dtype=np.float64)
        nb = self.search.search(s.astype(np.float32), s)
        w = neighbour_weights(nb.distances[None], self.options.weighting)[0]
        action = vinn_actions(nb.ids[None], w[None], self.states, self.next_row, current=s[None],
                              mode=self.options.mode, last_row=self.last_row,
                              min_step=self.options.min_step, targets=self.targets)[0]
        self.search.remember(nb.ids, w)
        self._last = [{"policy": "state-nn", "row": int(i), "episode": int(self.episode[i]),
                       "next_row": int(self.next_row[i]), "state_distance": float(nb.distances[r]),
                       "weight": float(w[r])} for r, i in enumerate(nb.ids)]
        return action

    def explain(self) -> list[dict[str, Any]]:
        return [dict(d) for d in self._last]
