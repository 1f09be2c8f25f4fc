"""The per-frame tables a VINN policy acts from, built from a dataset's rows.

Row i of every table describes index row i (FAISS id i): the index artefact, the bundle and the
ablation's in-memory bundles all take them from here. ``rows`` must be whole episodes, in order,
so that each row's k-ahead row is inside the tables too.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def frame_tables(dataset: Any, rows: np.ndarray, k_ahead: int | None = None) -> dict[str, np.ndarray]:
    """``vinn.TABLES`` for ``rows`` of ``dataset`` (a ``holodex_cli.io.dataset.Dataset``), and
    the ``command`` table (each frame's commanded joint target) where the dataset stores one."""
    rows = np.asarray(rows, dtype=np.int64)
    to_index_row = np.full(dataset.num_frames, -1, dtype=np.int64)
    to_index_row[rows] = np.arange(len(rows))
    next_row = to_index_row[np.asarray(dataset.next_indices(k_ahead))[rows]]
    if (next_row < 0).any():
        raise ValueError("the rows are not whole episodes: a k-ahead row falls outside them")
    starts = {e.index: e.start for e in dataset.episodes}
    episode = np.asarray(dataset.episode_index[rows], dtype=np.int32)
    tables = {
        "state": np.asarray(dataset.states[rows], dtype=np.float32),
        "next_row": next_row,
        "episode": episode,
        "frame": rows - np.array([starts[int(e)] for e in episode], dtype=np.int64),
        "dataset_row": rows,
        "timestamp": np.asarray(dataset.timestamps[rows], dtype=np.int64),
    }
    commands = dataset.commands
    if commands is not None:
        tables["command"] = np.asarray(commands[rows], dtype=np.float32)
    return tables
