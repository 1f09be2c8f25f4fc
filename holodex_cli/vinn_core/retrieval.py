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
import dataclasses
from dataclasses import dataclass
from typing import Any, NamedTuple

import faiss
import numpy as np

# next_rows is also imported from here (the runtime and the export build the k-ahead table)
from holodex_cli.vinn_core.vinn import ACTION_MODES, WEIGHTINGS, movable_rows, next_rows, true_l2


@dataclass
class VinnOptions:
    """The VINN policy's options; set at export, overridable at load.

    The defaults are Holo-Dex's deployed rule: the single nearest frame that is not among the
    last picks (Holo-Dex skipped 10; here 40, with the movable-frame filter of ``min_step``). Measured in the rig (``bench/vinn_closed_loop.py``, README "Results"), VINN's own
    k = 5 softmax average stalls: neighbours from different phases of the demos average to a
    small action, the hand barely moves, the image stays the same and so do the neighbours.
    """

    k: int = 1
    weighting: str = "nearest"  # softmax (VINN) | uniform | nearest
    temperature: float = 1.0  # softmax temperature T, in embedding-distance units
    mode: str = "current"  # current: sum w s_{t*+k} - s_t; relative: sum w (s_{t*+k} - s_{t*})
    k_ahead: int | None = None  # steps ahead in the neighbour's episode; None = dataset skip
    # recency buffer size B (Holo-Dex used 10); 0 = off. 40 with min_step 0.1 and frame-skip 1
    # beat 20 with frame-skip 2 summed over rotate, can-spin and spin (development seeds; README
    # "Results"), most on the palm-up tasks
    buffer: int = 40
    state_weight: float = 0.0  # λ of the state term (T-Dex); 0 = images only
    candidates: int | None = None  # fetched from FAISS before re-ranking (state term only)
    # L2 in state units (rad for joints). Frames whose own demo never gets this far from the
    # current state again are passed over (the still tail after a demo finished: picked, they
    # stall the hand for good), and the target moves on in the neighbour's demo until it is this
    # far (Holo-Dex's dynamic k). 0 = off. 0.1 measured in the rig (README "Results").
    min_step: float = 0.1
    # follow the chosen demo for this many ticks before the next query; 0 = query every tick
    follow: int = 0

    def validate(self) -> "VinnOptions":
        """Raise ValueError naming the bad option; returns self."""
        def need(ok: bool, message: str) -> None:
            if not ok:
                raise ValueError(message)

        need(isinstance(self.k, (int, np.integer)) and self.k >= 1, f"k must be an integer >= 1, got {self.k!r}")
        need(self.weighting in WEIGHTINGS,
             f"unknown weighting {self.weighting!r}; choose one of {', '.join(WEIGHTINGS)}")
        need(np.isfinite(self.temperature) and self.temperature > 0,
             f"temperature must be > 0, got {self.temperature!r}")
        need(self.mode in ACTION_MODES, f"unknown action mode {self.mode!r}; choose one of {', '.join(ACTION_MODES)}")
        need(self.k_ahead is None or (isinstance(self.k_ahead, (int, np.integer)) and self.k_ahead >= 0),
             f"k_ahead must be an integer >= 0, got {self.k_ahead!r}")
        need(isinstance(self.buffer, (int, np.integer)) and self.buffer >= 0,
             f"buffer must be an integer >= 0, got {self.buffer!r}")
        need(np.isfinite(self.state_weight) and self.state_weight >= 0,
             f"state_weight must be >= 0, got {self.state_weight!r}")
        need(np.isfinite(self.min_step) and self.min_step >= 0,
             f"min_step must be >= 0, got {self.min_step!r}")
        need(isinstance(self.follow, (int, np.integer)) and self.follow >= 0,
             f"follow must be an integer >= 0, got {self.follow!r}")
        need(self.candidates is None or (isinstance(self.candidates, (int, np.integer)) and self.candidates >= 1),
             f"candidates must be an integer >= 1, got {self.candidates!r}")
        return self

    def replace(self, **changes: Any) -> "VinnOptions":
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown VINN option(s) {', '.join(unknown)}; options: {', '.join(sorted(names))}")
        return dataclasses.replace(self, **changes).validate()

    def fetch_count(self) -> int:
        base = self.k + self.buffer
        if self.state_weight > 0 or self.min_step > 0:
            return max(base, self.candidates or max(64, 4 * base))
        return base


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
