"""Crop and resize, shared by ingest (dataset frames) and the runtime (live frames).

Both sides use this one torch implementation so that a live image goes through exactly the
pixels-to-pixels mapping the dataset's frames went through. Imports numpy and torch only.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

Crop = tuple[int, int, int, int]  # x, y, w, h in source pixels


def parse_crop(text: str) -> Crop:
    """``"x,y,w,h"`` -> tuple; raises ValueError with the expected form."""
    parts = text.split(",")
    if len(parts) != 4:
        raise ValueError(f"crop {text!r} must be x,y,w,h")
    x, y, w, h = (int(p) for p in parts)
    if x < 0 or y < 0 or w <= 0 or h <= 0:
        raise ValueError(f"crop {text!r} must have x,y >= 0 and w,h > 0")
    return x, y, w, h


def check_crop(crop: Crop | None, height: int, width: int) -> None:
    if crop is None:
        return
    x, y, w, h = crop
    if x + w > width or y + h > height:
        raise ValueError(f"crop {x},{y},{w},{h} exceeds the image ({width}x{height})")


def crop_resize(images: np.ndarray | torch.Tensor, crop: Crop | None = None,
                size: Sequence[int] | int | None = None, *, nearest: bool = False) -> np.ndarray:
    """Crop then resize a batch of images.

    ``images``: (N, H, W, C) or (N, H, W) uint8/uint16. ``size``: output (height, width) or one
    int for a square. Colour is resized with antialiased bilinear filtering and rounded back to
    the input dtype; ``nearest=True`` (for depth) never mixes values.
    """
    arr = images if isinstance(images, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(images))
    squeeze = arr.ndim == 3
    if squeeze:
        arr = arr.unsqueeze(-1)
    if crop is not None:
        x, y, w, h = crop
        check_crop(crop, arr.shape[1], arr.shape[2])
        arr = arr[:, y:y + h, x:x + w]
    if size is not None:
        out_hw = (int(size), int(size)) if isinstance(size, (int, np.integer)) else tuple(int(s) for s in size)
        if tuple(arr.shape[1:3]) != out_hw:
            dtype = arr.dtype
            chw = arr.permute(0, 3, 1, 2)
            hi = 65535 if dtype == torch.uint16 else 255
            if dtype == torch.uint8 and not nearest and chw.device.type == "cpu":
                # torch's native uint8 antialiased path (what torchvision's resize uses): ~6x
                # faster than going through float, and deterministic.
                res = F.interpolate(chw.contiguous(memory_format=torch.channels_last), size=out_hw,
                                    mode="bilinear", align_corners=False, antialias=True)
                arr = res.permute(0, 2, 3, 1)
                out = arr.contiguous().numpy()
                return out[..., 0] if squeeze else out
            chw = chw.float()  # exact for uint8/uint16 values
            if nearest:
                res = F.interpolate(chw, size=out_hw, mode="nearest-exact")
            else:
                res = F.interpolate(chw, size=out_hw, mode="bilinear", align_corners=False,
                                    antialias=True).round_().clamp_(0, hi)
            res = res.to(torch.int32).to(dtype)
            arr = res.permute(0, 2, 3, 1)
    out = arr.contiguous().numpy()
    return out[..., 0] if squeeze else out


def to_model_input(images: torch.Tensor, image_size: int | None, mean: Sequence[float],
                   std: Sequence[float]) -> torch.Tensor:
    """uint8 (N, H, W, 3) RGB on any device -> normalised float (N, 3, S, S) model input.

    The one place where frames become model input, used for training-time embedding, index
    building and the runtime alike.
    """
    x = images.permute(0, 3, 1, 2).float().div_(255.0)
    if image_size is not None and tuple(x.shape[-2:]) != (image_size, image_size):
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", align_corners=False,
                          antialias=True)
    m = torch.as_tensor(mean, dtype=x.dtype, device=x.device).view(1, -1, 1, 1)
    s = torch.as_tensor(std, dtype=x.dtype, device=x.device).view(1, -1, 1, 1)
    return (x - m) / s
