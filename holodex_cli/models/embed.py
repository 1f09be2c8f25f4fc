"""Batched inference: uint8 frames -> backbone features, as the index builder and validation use.

Frames go through :func:`holodex_cli.imageops.to_model_input` (resize to the spec's image size
with antialiasing, then the spec's normalisation) exactly like live frames at run time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from holodex_cli.imageops import to_model_input
from holodex_cli.progress import ProgressFactory, null_progress


def autocast_dtype(precision: str) -> torch.dtype | None:
    return {"bf16": torch.bfloat16, "fp16": torch.float16}.get(precision)


def embed(backbone: nn.Module, spec: Any, images: np.ndarray | torch.Tensor, batch_size: int = 256,
          device: str | torch.device = "cpu", *, precision: str = "fp32",
          channels_last: bool = False, progress: ProgressFactory = null_progress) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB (numpy, memmap or tensor) -> (N, feature_dim) float32 features.

    ``spec`` is an :class:`~holodex_cli.models.encoder_store.EncoderSpec` (image_size, mean,
    std are used). The backbone runs in eval mode under ``torch.inference_mode`` and is put back
    in its previous mode afterwards; it must already be on ``device``.
    """
    device = torch.device(device)
    n = len(images)  # an array, a memmap, a tensor or a RowView
    dim = int(getattr(spec, "feature_dim", 0) or getattr(backbone, "feature_dim"))
    out = np.empty((n, dim), dtype=np.float32)
    was_training = backbone.training
    backbone.eval()
    dtype = autocast_dtype(precision)
    try:
        with torch.inference_mode(), progress("embed", total=n, unit="img") as task:
            for start in range(0, n, batch_size):
                chunk = images[start:start + batch_size]
                if not isinstance(chunk, torch.Tensor):
                    chunk = torch.from_numpy(np.array(chunk))  # a copy: memmaps are read-only
                x = to_model_input(chunk.to(device, non_blocking=True), spec.image_size,
                                   spec.mean, spec.std)
                if channels_last:
                    x = x.contiguous(memory_format=torch.channels_last)
                with torch.autocast(device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
                    feats = backbone(x)
                out[start:start + len(chunk)] = feats.float().cpu().numpy()
                task.advance(len(chunk))
    finally:
        backbone.train(was_training)
    return out
