"""VINN's offline evaluation protocol: how well do nearest demo frames predict held-out actions?

Split by demo; for every held-out frame find its nearest training frames in embedding space
(FAISS ``IndexFlatL2``, squared distances turned into true L2 for the softmax weights), predict
``a_t = sum_i w_i s_{t*_i + k} - s_t`` (``holodex_cli.vinn_core.vinn``) for k = 1..K neighbours and
compare with the demonstrated ``s_{t+k} - s_t``. Errors are z-scored per state dimension with
the training actions' std, so every joint counts alike and 1.0 is "as bad as the spread of the
actions"; the mean-action predictor gives the floor any useful embedding must beat. Used by
training validation and by the ablation stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from holodex_cli.threads import set_threads
from holodex_cli.vinn_core.vinn import neighbour_weights, true_l2, vinn_actions


@dataclass
class OfflineResult:
    ks: list[int]
    mse: list[float]  # z-scored action MSE per k (same order as ks)
    mean_action_mse: float  # z-scored MSE of always predicting the mean training action
    weighting: str
    temperature: float
    mode: str  # "current": sum w s_{t*+k} - s_t (the deployed rule); "relative": neighbours' actions
    num_train: int
    num_queries: int

    def at(self, k: int) -> float:
        """MSE for ``k`` neighbours (the largest evaluated k <= ``k``)."""
        usable = [i for i, kk in enumerate(self.ks) if kk <= k]
        return self.mse[usable[-1] if usable else 0]

    def to_dict(self) -> dict:
        return {"ks": self.ks, "mse": self.mse, "mean_action_mse": self.mean_action_mse,
                "weighting": self.weighting, "temperature": self.temperature,
                "mode": self.mode, "num_train": self.num_train, "num_queries": self.num_queries}


def local_next(rows: np.ndarray, next_index: np.ndarray) -> np.ndarray:
    """Map dataset-wide next rows of ``rows`` to positions within ``rows``.

    ``rows`` must hold whole episodes (the next row of every row is among them).
    """
    rows = np.asarray(rows, dtype=np.int64)
    order = np.argsort(rows, kind="stable")
    nxt = np.asarray(next_index)[rows]
    pos = np.searchsorted(rows[order], nxt)
    pos = np.minimum(pos, len(rows) - 1)
    if len(rows) and not np.array_equal(rows[order][pos], nxt):
        raise ValueError("rows must contain whole episodes: some next rows are outside them")
    return order[pos]


def knn_search(train_emb: np.ndarray, query_emb: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(true L2 distances, ids), each (Q, k), nearest first."""
    import faiss

    train = np.ascontiguousarray(train_emb, dtype=np.float32)
    query = np.ascontiguousarray(query_emb, dtype=np.float32)
    index = faiss.IndexFlatL2(train.shape[1])
    index.add(train)
    sq, ids = index.search(query, k)
    d = true_l2(sq.astype(np.float64))
    d[ids < 0] = np.inf
    return d, ids


def offline_eval(train_emb: np.ndarray, train_states: np.ndarray, train_next: np.ndarray,
                 query_emb: np.ndarray, query_states: np.ndarray, query_next: np.ndarray,
                 ks: Iterable[int] = range(1, 11), weighting: str = "softmax",
                 temperature: float = 1.0, mode: str = "current",
                 threads: int | None = None) -> OfflineResult:
    """Z-scored action MSE of VINN on held-out frames, per number of neighbours k.

    ``*_next`` index into the same split's states (row k-ahead within its episode, clamped;
    see :func:`local_next`). ks larger than the training set are dropped. ``mode`` is
    :func:`holodex_cli.vinn_core.vinn.vinn_actions`'s: ``"current"`` predicts ``sum w s_{t*+k} - s_t``
    (what the deployed policy does, so it also scores how close the neighbours' states are);
    ``"relative"`` predicts the neighbours' own actions ``sum w (s_{t*+k} - s_{t*})``.
    """
    train_states = np.asarray(train_states, dtype=np.float64)
    query_states = np.asarray(query_states, dtype=np.float64)
    n_train, n_query = len(train_states), len(query_states)
    if n_train == 0 or n_query == 0:
        raise ValueError("offline evaluation needs at least one training and one held-out frame")
    ks = sorted({int(k) for k in ks if 1 <= int(k) <= n_train})
    if not ks:
        raise ValueError(f"no usable k: the training set has {n_train} frames")
    set_threads(threads)
    train_actions = train_states[np.asarray(train_next)] - train_states
    true = query_states[np.asarray(query_next)] - query_states
    scale = train_actions.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)

    def zmse(pred: np.ndarray) -> float:
        return float(np.mean(((pred - true) / scale) ** 2))

    dist, ids = knn_search(train_emb, query_emb, max(ks))
    mse = []
    for k in ks:
        w = neighbour_weights(dist[:, :k], weighting, temperature)
        pred = vinn_actions(ids[:, :k], w, train_states, np.asarray(train_next),
                            current=query_states, mode=mode)
        mse.append(zmse(pred))
    mean_pred = np.broadcast_to(train_actions.mean(axis=0), true.shape)
    return OfflineResult(ks=ks, mse=mse, mean_action_mse=zmse(mean_pred), weighting=weighting,
                         temperature=float(temperature), mode=mode, num_train=n_train,
                         num_queries=n_query)
