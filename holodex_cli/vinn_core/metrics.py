"""Offline metrics of a cell: held-out action MSE, z-scored per dimension.

All policies of one seed are scored against the same targets (``s_{t+k} - s_t`` of the
held-out frames) and the same per-dimension scale (the standard deviation of the actions of
that seed's *training* episodes), so numbers are comparable across policies, algorithms and
dataset sizes. The mean-action predictor therefore scores about 1.0.

VINN is scored for every k from a single FAISS search for the largest k: the neighbours of the
smaller k are its prefix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from holodex_cli.vinn_core.offline import knn_search
from holodex_cli.vinn_core.vinn import neighbour_weights, vinn_actions


@dataclass
class ActionScale:
    std: np.ndarray  # (D,) per-dimension scale of the training actions

    @classmethod
    def from_actions(cls, actions: np.ndarray) -> "ActionScale":
        s = np.asarray(actions, dtype=np.float64).std(axis=0)
        return cls(std=np.where(s > 1e-8, s, 1.0))


def zscored_mse(pred: np.ndarray, target: np.ndarray, scale: ActionScale) -> float:
    diff = (np.asarray(pred, np.float64) - np.asarray(target, np.float64)) / scale.std
    return float(np.mean(diff ** 2))


def mean_action_mse(train_actions: np.ndarray, target: np.ndarray, scale: ActionScale) -> float:
    """The mean-action predictor: every query gets the training set's mean action."""
    pred = np.broadcast_to(np.asarray(train_actions, np.float64).mean(axis=0), target.shape)
    return zscored_mse(pred, target, scale)


@dataclass
class VinnEval:
    mse: dict[int, float]  # k -> z-scored MSE
    neighbours: np.ndarray  # (Q, kmax) dataset rows of the neighbours of every query (-1 = none)
    distances: np.ndarray  # (Q, kmax) true L2 distances


def vinn_offline(embeddings: np.ndarray, db_rows: np.ndarray, query_rows: np.ndarray,
                 states: np.ndarray, next_index: np.ndarray, ks: Sequence[int],
                 scale: ActionScale, *, weighting: str = "softmax",
                 temperature: float = 1.0, mode: str = "relative") -> VinnEval:
    """Held-out MSE of VINN with database ``db_rows`` for every k in ``ks``.

    ``embeddings`` holds one row per dataset row (computed once per encoder and reused for
    every dataset size and k); ``states``/``next_index`` are the dataset's tables. ``mode``
    "relative" predicts the neighbours' own actions ``s_{t*+k} - s_{t*}`` (VINN's offline
    protocol), "current" the deployed ``s_{t*+k} - s_t``.
    """
    db_rows = np.asarray(db_rows, dtype=np.int64)
    query_rows = np.asarray(query_rows, dtype=np.int64)
    kmax = max(ks)
    dist, local = knn_search(embeddings[db_rows], embeddings[query_rows], kmax)
    rows = np.where(local < 0, -1, db_rows[np.maximum(local, 0)])
    states = np.asarray(states)
    current = states[query_rows].astype(np.float64)
    target = states[next_index[query_rows]].astype(np.float64) - current
    out = {}
    for k in ks:
        w = neighbour_weights(dist[:, :k], weighting, temperature)
        pred = vinn_actions(rows[:, :k], w, states, next_index, current, mode=mode)
        out[int(k)] = zscored_mse(pred, target, scale)
    return VinnEval(mse=out, neighbours=rows, distances=dist)
