"""VINN's action rule: weight the k nearest demo frames, move towards their future states.

``a_t = sum_i w_i * s_{t*_i + k} - s_t`` (mode ``"current"``, the default) or the
neighbour-relative ``sum_i w_i * (s_{t*_i + k} - s_{t*_i})`` (mode ``"relative"``), with
``w = softmax(-d / T)`` over true Euclidean distances (VINN), uniform, or the single nearest.
``s_{t*+k}`` is read from a target table: the measured states, or the commanded joint targets
of the same frames (``VinnOptions.target``); the distances that move the row on are always
measured states. Pure numpy: used by the runtime, the offline evaluation and the ablation alike.
"""

from __future__ import annotations

import numpy as np

from holodex_cli.vinn_core.options import ACTION_MODES, WEIGHTINGS

# The per-frame tables a VINN policy acts from (row i = FAISS id i): in the index artefact and
# in the bundle alike.
TABLES = ("state", "next_row", "episode", "frame", "dataset_row", "timestamp")
# Present where the dataset recorded a command topic: each frame's commanded joint target.
OPTIONAL_TABLES = ("command",)


def next_rows(episode: np.ndarray, k: int) -> np.ndarray:
    """Row ``k`` ahead of each row within its run of equal episode ids, clamped at the run's end.

    The one k-ahead function: the dataset's ``next_index`` (``io.dataset.next_indices``), the
    index's and the bundle's ``next_row`` tables all come from it. The tables keep each
    episode's frames contiguous and in order, so this recomputes the k-ahead table for any k
    without the dataset.
    """
    episode = np.asarray(episode)
    n = len(episode)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    change = np.flatnonzero(episode[1:] != episode[:-1]) + 1
    ends = np.concatenate([change, [n]]) - 1  # last row of each run
    run_of_row = np.repeat(np.arange(len(ends)), np.diff(np.concatenate([[0], ends + 1])))
    return np.minimum(np.arange(n, dtype=np.int64) + int(k), ends[run_of_row]).astype(np.int64)


def true_l2(squared: np.ndarray) -> np.ndarray:
    """FAISS ``IndexFlatL2`` returns squared distances; VINN's softmax wants true ones."""
    return np.sqrt(np.maximum(squared, 0.0))


def neighbour_weights(distances: np.ndarray, weighting: str = "softmax",
                      temperature: float = 1.0) -> np.ndarray:
    """(Q, k) true distances, sorted ascending per row -> (Q, k) weights summing to 1.

    Padding neighbours (FAISS returns -1 ids with infinite distance when fewer than k exist)
    get weight 0 as long as the distance is given as ``inf``.
    """
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"distances must be (queries, k), got shape {d.shape}")
    finite = np.isfinite(d)
    if weighting == "nearest":
        w = np.zeros_like(d)
        w[np.arange(d.shape[0]), np.argmin(np.where(finite, d, np.inf), axis=1)] = 1.0
        return w
    if weighting == "uniform":
        w = finite.astype(np.float64)
    elif weighting == "softmax":
        if temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        logits = np.where(finite, -d / temperature, -np.inf)
        logits -= logits.max(axis=1, keepdims=True)
        w = np.exp(logits)
    else:
        raise ValueError(f"unknown weighting {weighting!r}; choose one of {', '.join(WEIGHTINGS)}")
    return w / w.sum(axis=1, keepdims=True)


def advance_rows(rows: np.ndarray, reference: np.ndarray, states: np.ndarray,
                 last_row: np.ndarray, min_distance: float) -> np.ndarray:
    """Move each row forward in its own demo until its state is ``min_distance`` from ``reference``.

    rows: (Q, k) future rows (already ``k_ahead`` past the neighbours); reference: (Q, D) or
    (Q, k, D) states to measure from; last_row: (N,) the last row of each row's demo. A row stops
    at its demo's end. This is Holo-Dex's deploy-time dynamic k (``min_action_distance``): a
    neighbour inside a pause of the demonstrator would otherwise command a zero action, and a
    policy that does not move sees the same image and picks the same pause again.
    """
    rows = np.array(rows, dtype=np.int64, copy=True)
    if min_distance <= 0 or rows.size == 0:
        return rows
    ref = np.asarray(reference, dtype=np.float64)
    if ref.ndim == 2:
        ref = ref[:, None, :]
    end = last_row[np.maximum(rows, 0)]
    while True:
        near = np.linalg.norm(states[np.maximum(rows, 0)] - ref, axis=-1) < min_distance
        move = near & (rows < end) & (rows >= 0)
        if not move.any():
            return rows
        rows[move] += 1


def movable_rows(rows: np.ndarray, reference: np.ndarray, states: np.ndarray,
                 last_row: np.ndarray, min_distance: float) -> np.ndarray:
    """Whether each row's demo, from that row on, ever gets ``min_distance`` from ``reference``.

    rows: (Q,) future rows; reference: (Q, D). False marks a neighbour whose demo has nothing
    left to do from here: a frame in the still tail after the demonstrator finished (hand open,
    object at rest), whose action would be zero however far ``advance_rows`` moves on. Such
    frames look like any paused state, so a policy that keeps picking them never moves again.
    """
    rows = np.asarray(rows, dtype=np.int64)
    if min_distance <= 0 or rows.size == 0:
        return np.ones(rows.shape, dtype=bool)
    ref = np.asarray(reference, dtype=np.float64)
    far = advance_rows(rows[:, None], ref[:, None, :], states, last_row, min_distance)[:, 0]
    return np.linalg.norm(states[far] - ref, axis=-1) >= min_distance


def vinn_actions(neighbours: np.ndarray, weights: np.ndarray, states: np.ndarray,
                 next_index: np.ndarray, current: np.ndarray | None = None,
                 mode: str = "current", *, last_row: np.ndarray | None = None,
                 min_step: float = 0.0, targets: np.ndarray | None = None) -> np.ndarray:
    """Actions for Q queries.

    neighbours: (Q, k) row ids into the state table; weights: (Q, k); states: (N, D) table;
    next_index: (N,) row k-ahead within each row's episode (already clamped); current: (Q, D)
    robot states (mode ``"current"`` only). With ``min_step`` > 0 each neighbour's future row
    moves on in its demo (``advance_rows``) until its state is that far from the reference
    (the current state, or the neighbour's own in mode ``"relative"``); ``last_row`` is needed.
    targets: (N, D) what ``s_{t*+k}`` is read from (default ``states``), e.g. the commanded
    joint targets of the same rows.
    """
    neighbours = np.asarray(neighbours)
    safe = np.where(neighbours < 0, 0, neighbours)  # padded ids carry weight 0
    rows = next_index[safe]
    if min_step > 0:
        if last_row is None:
            raise ValueError("min_step needs last_row (each row's last row in its demo)")
        if mode == "current" and current is None:
            raise ValueError("mode 'current' needs the current state")
        ref = np.asarray(current) if mode == "current" else states[safe]
        rows = advance_rows(rows, ref, states, last_row, min_step)
    future = (states if targets is None else targets)[rows].astype(np.float64)  # (Q, k, D)
    w = np.asarray(weights, dtype=np.float64)[..., None]
    if mode == "current":
        if current is None:
            raise ValueError("mode 'current' needs the current state")
        return (w * future).sum(axis=1) - np.asarray(current, dtype=np.float64)
    if mode == "relative":
        return (w * (future - states[safe].astype(np.float64))).sum(axis=1)
    raise ValueError(f"unknown action mode {mode!r}; choose one of {', '.join(ACTION_MODES)}")
