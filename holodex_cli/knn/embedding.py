"""Embedding dataset frames with an encoder, batched, the same way the runtime embeds live ones.

Frames go through ``imageops.to_model_input`` (via ``models.embed``: resize to the encoder's
input size, normalise), the one preprocessing path shared by training, index building and the
runtime. Several cameras give one embedding each, concatenated in camera order.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch import nn

from holodex_cli.models.embed import embed
from holodex_cli.models.encoder_store import EncoderSpec
from holodex_cli.progress import ProgressFactory, null_progress


def _runs(rows: np.ndarray, limit: int) -> list[tuple[int, int]]:
    """Contiguous [start, stop) row ranges covering ``rows`` in order, each at most ``limit`` long."""
    out: list[tuple[int, int]] = []
    if len(rows) == 0:
        return out
    breaks = np.flatnonzero(np.diff(rows) != 1) + 1
    for run in np.split(rows, breaks):
        for i in range(0, len(run), limit):
            piece = run[i:i + limit]
            out.append((int(piece[0]), int(piece[-1]) + 1))
    return out


def embed_frames(backbone: nn.Module, spec: EncoderSpec, images: np.ndarray, rows: np.ndarray,
                 *, batch_size: int = 64, device: str | torch.device = "cpu",
                 task=None) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB frames (e.g. a memmap) at ``rows`` -> (len(rows), F) float32.

    Contiguous row ranges are read straight from the memmap and embedded by
    ``models.embed.embed`` (the one batched inference loop); ``task`` advances per range.
    """
    if batch_size < 1:
        raise ValueError(f"batch size must be >= 1, got {batch_size}")
    rows = np.asarray(rows, dtype=np.int64)
    out = np.empty((len(rows), spec.feature_dim), dtype=np.float32)
    done = 0
    for start, stop in _runs(rows, limit=batch_size * 4):
        out[done:done + stop - start] = embed(backbone, spec, np.array(images[start:stop]),
                                              batch_size=batch_size, device=device)
        done += stop - start
        if task is not None:
            task.advance(stop - start)
    return out


def embed_dataset(backbone: nn.Module, spec: EncoderSpec, dataset, cameras: Sequence[str],
                  rows: np.ndarray, *, batch_size: int = 64, device: str | torch.device = "cpu",
                  progress: ProgressFactory = null_progress) -> np.ndarray:
    """Embeddings of ``rows`` for each camera, concatenated: (len(rows), F * len(cameras))."""
    parts = []
    with progress("embedding frames", total=len(rows) * len(cameras), unit="frames") as task:
        for cam in cameras:
            parts.append(embed_frames(backbone, spec, dataset.images(cam), rows,
                                      batch_size=batch_size, device=device, task=task))
    if not parts:
        return np.zeros((len(rows), 0), dtype=np.float32)
    return np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=np.float32)
