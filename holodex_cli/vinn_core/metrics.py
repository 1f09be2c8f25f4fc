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
    out = neighbour_mse(rows, dist, query_rows, states, next_index, ks, scale,
                        weighting=weighting, temperature=temperature, mode=mode)
    return VinnEval(mse=out, neighbours=rows, distances=dist)


def neighbour_mse(neighbours: np.ndarray, distances: np.ndarray, query_rows: np.ndarray,
                  states: np.ndarray, next_index: np.ndarray, ks: Sequence[int],
                  scale: ActionScale, *, weighting: str = "softmax", temperature: float = 1.0,
                  mode: str = "relative") -> dict[int, float]:
    """The held-out figure from neighbours already found: k -> z-scored action MSE.

    The one scoring path of the offline protocol: the ablation (and so the report and the
    quickstart) finds the neighbours with :func:`vinn_offline`'s exact search over its own
    embeddings, ``holodex act`` with the bundle's index; both score them here. ``neighbours``:
    (Q, kmax) dataset rows, nearest first (-1 = none); ``distances``: their true L2 distances
    (inf where none). The targets are ``s_{t+k} - s_t`` of ``query_rows``, measured states
    (never commands: every policy, BC included, is scored on the same targets).
    """
    states = np.asarray(states)
    next_index = np.asarray(next_index)
    query_rows = np.asarray(query_rows, dtype=np.int64)
    current = states[query_rows].astype(np.float64)
    target = states[next_index[query_rows]].astype(np.float64) - current
    out = {}
    for k in ks:
        w = neighbour_weights(np.asarray(distances)[:, :k], weighting, temperature)
        pred = vinn_actions(np.asarray(neighbours)[:, :k], w, states, next_index, current, mode=mode)
        out[int(k)] = zscored_mse(pred, target, scale)
    return out


def one_second_frames(hz: float) -> int:
    """Frames in one second of a dataset stored at ``hz``: the horizon of the 1 s action error."""
    return max(1, int(round(float(hz))))


def random_pick_mse(train_actions: np.ndarray, target: np.ndarray, scale: ActionScale) -> float:
    """A random database frame's action as the prediction, in expectation (exact, no sampling).

    A single neighbour's action carries the full spread of one sample, so over random picks the
    z-scored MSE is the mean action's plus the actions' own variance (about 1.0 on this scale):
    about 2.0 where the mean action scores 1.0. This, not the mean action, is the chance level of
    a single-nearest (``nearest``) VINN policy; an averaging predictor (BC, or VINN averaging many
    neighbours) is judged against the mean action.
    """
    train = np.asarray(train_actions, np.float64)
    return mean_action_mse(train, target, scale) + float(np.mean(train.var(axis=0) / scale.std ** 2))


def retrieval_action_error(neighbour_rows: np.ndarray, query_rows: np.ndarray, db_rows: np.ndarray,
                           states: np.ndarray, next_index: np.ndarray,
                           frames: np.ndarray | None = None,
                           scale_rows: np.ndarray | None = None) -> dict[str, float]:
    """The nearest frame's own action ``s[t*+h] - s[t*]`` against the query's ``s[t+h] - s[t]``
    (``next_index`` is h ahead), z-scored per joint by the std of the database's h-step actions,
    beside the mean action and a random pick (:func:`random_pick_mse`) on the same frames.

    ``neighbour_rows``: (Q,) dataset rows of each query's nearest database frame; ``frames``: an
    optional (Q,) mask of the queries to score (e.g. the moving ones); ``scale_rows``: the rows
    whose actions set the scale (default ``db_rows``; the report takes every training episode of
    the seed, so that databases of different sizes are scored alike).
    """
    states = np.asarray(states, np.float64)
    next_index = np.asarray(next_index)
    db_rows, query_rows = np.asarray(db_rows, np.int64), np.asarray(query_rows, np.int64)
    neighbour_rows = np.asarray(neighbour_rows, np.int64)
    keep = np.ones(len(query_rows), bool) if frames is None else np.asarray(frames, bool)
    if not keep.any():
        raise ValueError("no frames to score")
    train = states[next_index[db_rows]] - states[db_rows]
    ref = db_rows if scale_rows is None else np.asarray(scale_rows, np.int64)
    scale = ActionScale.from_actions(states[next_index[ref]] - states[ref])
    q, nb = query_rows[keep], neighbour_rows[keep]
    target = states[next_index[q]] - states[q]
    pred = states[next_index[nb]] - states[nb]
    return {"nearest": zscored_mse(pred, target, scale),
            "mean_action": mean_action_mse(train, target, scale),
            "random_pick": random_pick_mse(train, target, scale), "frames": int(keep.sum())}


def one_second_error(dataset, nearest_rows: np.ndarray, query_rows: np.ndarray,
                     db_rows: np.ndarray, scale_rows: np.ndarray | None = None) -> dict[str, float]:
    """:func:`retrieval_action_error` over one second of ``dataset`` (a ``Dataset``): the offline
    figure that tracks closed-loop success (``bench/offline_vs_closed_loop.py``, README
    "Results"), with its chance levels and ``frames_ahead``."""
    steps = one_second_frames(dataset.hz)
    out = retrieval_action_error(nearest_rows, query_rows, db_rows, dataset.states,
                                 dataset.next_indices(steps), scale_rows=scale_rows)
    return {"frames_ahead": steps, **out}
