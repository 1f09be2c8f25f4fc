"""Training frames: read once from the memory-mapped dataset, resized once, kept as uint8.

Samples are (row, camera) pairs: with several cameras every camera's frame of a row is its own
sample (camera-major order: all rows of the first camera, then the next), so one encoder learns
every view. Batches are drawn by index from the in-memory (or on-GPU) uint8 tensor; nothing is
decoded or resized per epoch.
"""

from __future__ import annotations

import logging
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from holodex_cli.imageops import crop_resize
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)

STATS_SAMPLE = 512  # frames per camera, for the models whose statistics come from a sample
_STATS_CHUNK_PIXELS = 1 << 22  # pixels per float64 pass of channel_stats (~100 MB)


def load_frames(dataset, cameras: Sequence[str], rows: np.ndarray, image_size: int,
                chunk: int = 256, progress: ProgressFactory = null_progress) -> torch.Tensor:
    """uint8 (len(cameras) * len(rows), S, S, 3): each camera's frames of ``rows``, resized.

    Resizing is antialiased bilinear (``imageops.crop_resize``), rounded back to uint8.
    """
    rows = np.asarray(rows, dtype=np.int64)
    out = torch.empty((len(cameras) * len(rows), image_size, image_size, 3), dtype=torch.uint8)
    with progress("load frames", total=len(out), unit="img") as task:
        for c, cam in enumerate(cameras):
            images = dataset.images(cam)
            for start in range(0, len(rows), chunk):
                sel = rows[start:start + chunk]
                resized = crop_resize(np.asarray(images[sel]), size=image_size)
                base = c * len(rows) + start
                out[base:base + len(sel)] = torch.from_numpy(resized)
                task.advance(len(sel))
    return out


def channel_stats(frames: Any, *, sample: int | None = None, seed: int = 0
                  ) -> tuple[list[float], list[float]]:
    """Per-channel mean and std, on [0, 1] pixel values, of uint8 (N, H, W, 3) frames.

    The input normalisation of every image model here: the SSL encoder's over all its training
    frames, BC's and the random-init encoder's over ``sample`` frames per camera (drawn without
    replacement with ``seed``, the cost of reading full-size frames). ``frames``: an array or CPU
    tensor, or a mapping camera -> frames, pooled. Sums in float64; a flat channel keeps std 1/255.
    """
    groups = list(frames.values()) if isinstance(frames, Mapping) else [frames]
    rng = np.random.default_rng(seed)
    total = np.zeros(3, dtype=np.float64)
    total_sq = np.zeros(3, dtype=np.float64)
    count = 0
    for images in groups:
        n = len(images)
        rows = (np.sort(rng.choice(n, size=min(sample, n), replace=False)) if sample is not None
                else np.arange(n))
        if not len(rows):
            continue
        per_chunk = max(1, _STATS_CHUNK_PIXELS // int(np.prod(images[rows[:1]].shape[1:3])))
        for start in range(0, len(rows), per_chunk):
            x = np.asarray(images[rows[start:start + per_chunk]]).reshape(-1, 3).astype(np.float64)
            total += x.sum(axis=0)
            total_sq += np.einsum("ij,ij->j", x, x)
            count += x.shape[0]
    mean = total / max(count, 1)
    std = np.maximum(np.sqrt(np.maximum(total_sq / max(count, 1) - mean * mean, 0.0)), 1.0)
    return (mean / 255.0).tolist(), (std / 255.0).tolist()  # std floor: 1 grey level


def place(frames: torch.Tensor, device: torch.device, max_fraction: float = 0.5) -> torch.Tensor:
    """Move frames to the GPU when they take at most ``max_fraction`` of its free memory."""
    if device.type == "cpu":
        return frames
    nbytes = frames.numel()
    if device.type == "cuda":
        free, _ = torch.cuda.mem_get_info(device)
        if nbytes > max_fraction * free:
            log.info("frames (%.1f GB) stay in host memory; batches are copied per step", nbytes / 1e9)
            return frames.pin_memory()
    return frames.to(device)
