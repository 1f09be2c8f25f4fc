"""Choosing the neighbours behind a VINN action: FAISS search, state term, recency buffer.

One query goes through three steps:

1. **Fetch** candidates from FAISS by image-embedding distance. Without the extras below exactly
   ``k`` are fetched. With a recency buffer of B, ``k + B`` are fetched so that ``k`` remain
   after the buffer's ids are dropped. With a state term, ``candidates`` are fetched (default
   ``max(64, 4 (k + B))``).
2. **Re-rank** (only with ``state_weight`` λ > 0, T-Dex's idea): the distance becomes
   ``‖e − e_i‖ + λ ‖s − s_i‖`` (both true Euclidean), and candidates are re-sorted by it. Only
   the fetched candidates are re-ranked, so a frame whose image is far but whose state is very
   close can be missed; raise ``candidates`` to widen the net (``candidates >= N`` is exact).
3. **Filter.** With ``min_step`` > 0, drop the frames whose own demo never gets ``min_step``
   from the current state again (``vinn.movable_rows``: the still tail after a demonstrator
   finished, which would command a zero action for ever). With ``buffer`` B > 0 (Holo-Dex's),
   drop the ids among the last B neighbours that contributed to an action (weight > 0). Then
   keep the best ``k``. With k = 1 the buffer means "do not re-pick the last B picks". A filter
   that would leave nothing is ignored for that query rather than returning nothing.

With ``follow`` F > 0 (T-Dex's open-loop idea, bounded) a query only happens every F + 1 ticks:
in between, the last neighbours move on by one row each in their own demos (stopping at a
demo's last row), keeping the distances of the query that chose them.

Imports numpy and faiss only (the runtime uses it).
"""

from __future__ import annotations

import collections
from typing import NamedTuple

import faiss
import numpy as np

# VinnOptions and next_rows are also imported from here (the runtime, the export, the references)
from holodex_cli.vinn_core.options import VinnOptions
from holodex_cli.vinn_core.vinn import movable_rows, next_rows, true_l2


def last_rows(episode: np.ndarray) -> np.ndarray:
    """The last row of each row's run of equal episode ids (its demo's final frame)."""
    return next_rows(episode, len(episode))


def unfinished(ids: np.ndarray, state: np.ndarray, states: np.ndarray, next_row: np.ndarray,
               last_row: np.ndarray, options: VinnOptions) -> np.ndarray:
    """(len(ids),) bool: the candidates ``min_step``'s filter keeps (all of them when it is off,
    or when it would keep none). The distance is from the current state in mode ``current`` and
    from the neighbour's own state in mode ``relative``, as the action is."""
    ids = np.asarray(ids, dtype=np.int64)
    if options.min_step <= 0 or not len(ids):
        return np.ones(len(ids), dtype=bool)
    ref = (np.broadcast_to(np.asarray(state, np.float64), (len(ids), len(state)))
           if options.mode == "current" else states[ids].astype(np.float64))
    alive = movable_rows(next_row[ids], ref, states, last_row, options.min_step)
    return alive if alive.any() else np.ones(len(ids), dtype=bool)


class Neighbours(NamedTuple):
    ids: np.ndarray  # (k,) rows into the tables, best first
    distances: np.ndarray  # (k,) the ranking distance (image + λ·state), true Euclidean
    image_distances: np.ndarray  # (k,) ‖e − e_i‖
    state_distances: np.ndarray  # (k,) ‖s − s_i‖ (computed even when λ = 0)


class RecencyBuffer:
    """The last B neighbour ids that contributed to an action."""

    def __init__(self, size: int):
        self._ids: collections.deque[int] = collections.deque(maxlen=max(int(size), 0))

    def add(self, ids: np.ndarray) -> None:
        if self._ids.maxlen:
            self._ids.extend(int(i) for i in ids)

    def contains(self, ids: np.ndarray) -> np.ndarray:
        held = set(self._ids)
        return np.fromiter((int(i) in held for i in ids), dtype=bool, count=len(ids))

    def clear(self) -> None:
        self._ids.clear()

    def __len__(self) -> int:
        return len(self._ids)


class NeighbourSearch:
    """Steps 1-3 above for one query at a time, over a FAISS index and its state table."""

    def __init__(self, index: faiss.Index, states: np.ndarray, options: VinnOptions,
                 episode: np.ndarray | None = None, next_row: np.ndarray | None = None):
        self.index = index
        self.states = np.asarray(states, dtype=np.float32)
        self.options = options
        if options.min_step > 0 and (episode is None or next_row is None):
            raise ValueError("min_step needs each row's episode and k-ahead row (the tables' "
                             "episode and next_row columns)")
        self._next_row = None if next_row is None else np.asarray(next_row, dtype=np.int64)
        self._last_row = None if episode is None else last_rows(episode)
        self.buffer = RecencyBuffer(options.buffer)
        if options.follow > 0 and episode is None:
            raise ValueError("follow needs each row's episode (the tables' episode column)")
        self._step = next_rows(episode, 1) if options.follow > 0 else None  # row -> next in its demo
        self._held: Neighbours | None = None  # the neighbours being followed
        self._followed = 0

    def search(self, embedding: np.ndarray, state: np.ndarray) -> Neighbours:
        """``embedding``: (E,) float32; ``state``: (D,) current robot state."""
        opts = self.options
        if self._held is not None and self._followed < opts.follow:
            held = self._held
            ids = self._step[held.ids]
            state_d = np.linalg.norm(self.states[ids].astype(np.float64)
                                     - np.asarray(state, np.float64), axis=1)
            self._held = Neighbours(ids, held.distances, held.image_distances, state_d)
            self._followed += 1
            return self._held
        found = self._query(embedding, state)
        if opts.follow > 0:
            self._held, self._followed = found, 0
        return found

    def _query(self, embedding: np.ndarray, state: np.ndarray) -> Neighbours:
        opts = self.options
        q = np.ascontiguousarray(embedding, dtype=np.float32).reshape(1, -1)
        fetch = min(opts.fetch_count(), self.index.ntotal)
        sq, ids = self.index.search(q, fetch)
        keep = ids[0] >= 0  # FAISS pads with -1 when it finds fewer
        ids = ids[0][keep].astype(np.int64)
        image_d = true_l2(sq[0][keep].astype(np.float64))
        state_d = np.linalg.norm(self.states[ids].astype(np.float64) - np.asarray(state, np.float64),
                                 axis=1)
        dist = image_d + opts.state_weight * state_d if opts.state_weight > 0 else image_d
        if opts.state_weight > 0:
            order = np.argsort(dist, kind="stable")
            ids, dist, image_d, state_d = ids[order], dist[order], image_d[order], state_d[order]
        if opts.min_step > 0:
            alive = unfinished(ids, state, self.states, self._next_row, self._last_row, opts)
            ids, dist, image_d, state_d = ids[alive], dist[alive], image_d[alive], state_d[alive]
        if len(self.buffer):
            fresh = ~self.buffer.contains(ids)
            if fresh.any():
                ids, dist, image_d, state_d = ids[fresh], dist[fresh], image_d[fresh], state_d[fresh]
        k = opts.k
        return Neighbours(ids[:k], dist[:k], image_d[:k], state_d[:k])

    def remember(self, ids: np.ndarray, weights: np.ndarray) -> None:
        """Put the neighbours that shaped the last action into the recency buffer."""
        self.buffer.add(np.asarray(ids)[np.asarray(weights) > 0])

    def reset(self) -> None:
        self.buffer.clear()
        self._held, self._followed = None, 0
