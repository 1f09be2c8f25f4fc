"""Training frames: read once from the memory-mapped dataset, resized once, kept as uint8.

Samples are (row, camera) pairs: with several cameras every camera's frame of a row is its own
sample (camera-major order: all rows of the first camera, then the next), so one encoder learns
every view. Batches are drawn by index from the in-memory (or on-GPU) uint8 tensor; nothing is
decoded or resized per epoch.
"""

from __future__ import annotations

import logging
from typing import Sequence

import numpy as np
import torch

from holodex_cli.imageops import crop_resize
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)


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


def channel_stats(frames: torch.Tensor, chunk: int = 4096) -> tuple[list[float], list[float]]:
    """Per-channel mean and std of uint8 (N, H, W, 3) frames, on [0, 1] pixel values."""
    total = torch.zeros(3, dtype=torch.float64)
    total_sq = torch.zeros(3, dtype=torch.float64)
    count = 0
    for start in range(0, len(frames), chunk):
        x = frames[start:start + chunk].reshape(-1, 3).to(torch.float64)
        total += x.sum(dim=0)
        total_sq += (x * x).sum(dim=0)
        count += x.shape[0]
    mean = total / max(count, 1)
    var = (total_sq / max(count, 1) - mean * mean).clamp(min=0)
    std = torch.sqrt(var).clamp(min=1.0)  # on the 0-255 scale; a flat channel keeps std 1/255
    return (mean / 255.0).tolist(), (std / 255.0).tolist()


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
