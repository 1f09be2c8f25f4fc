"""Batched image augmentations with per-sample random parameters, on the training device.

torchvision's v2 transforms applied to a batch draw one parameter set for the whole batch; here
every sample gets its own crop box, jitter factors, grayscale/blur decisions and blur sigma,
drawn from an explicit ``torch.Generator`` (deterministic for a seed). Ops that fire with
probability p are computed on the selected samples only.

Presets (DESIGN.md section 5):

* ``holodex`` (the default): colour jitter (brightness, contrast, saturation 0.8, hue 0.2) p=0.2,
  grayscale p=0.2, Gaussian blur p=0.2, no crop.
* ``vinn``: the same plus a random resized crop (area 0.6-1.0, aspect 3/4-4/3) back to the input
  size, done with one ``affine_grid``/``grid_sample`` over the batch.
* ``vinn-shuffle``: ``vinn`` plus the colour channels permuted (one of the five other orders) with
  p=0.5, before the jitter: hue stops telling objects apart. Measured on the development seeds
  (docs/results.md): it helped can-spin's unseen cans and cost rotate's unseen objects, so it is
  an option, not the default.

Differences from torchvision worth knowing: the jitter order is fixed (brightness, contrast,
saturation, hue) instead of shuffled per call; the crop's aspect ratio is clamped to what fits
the drawn area inside the image instead of being rejection-sampled. Blur: a separable Gaussian with kernel ~10% of the image
side (odd, >= 3) and sigma U(0.1, 2.0) pixels, as in SimCLR/BYOL.

Input is uint8 (N, S, S, 3) RGB; output is normalised float (N, 3, S, S) -- the
normalisation happens once, at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import torch
import torch.nn.functional as F

from holodex_cli.errors import UsageError

_GRAY = (0.299, 0.587, 0.114)


@dataclass(frozen=True)
class AugmentConfig:
    crop_scale: tuple[float, float] | None = None  # area fraction; None: no crop
    crop_ratio: tuple[float, float] = (3 / 4, 4 / 3)
    jitter: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 0.2)  # b, c, s, hue
    jitter_p: float = 0.2
    grayscale_p: float = 0.2
    blur_p: float = 0.2
    blur_sigma: tuple[float, float] = (0.1, 2.0)
    # probability of permuting the colour channels (a random one of the 5 other orders): the
    # encoder stops telling objects apart by hue, and a mark keeps its contrast to the body
    shuffle_p: float = 0.0


# the 6 orders of (R, G, B); 0 is the identity
CHANNEL_ORDERS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))

PRESETS: dict[str, AugmentConfig] = {
    "holodex": AugmentConfig(),
    "vinn": AugmentConfig(crop_scale=(0.6, 1.0)),
    "vinn-shuffle": AugmentConfig(crop_scale=(0.6, 1.0), shuffle_p=0.5),
    "none": AugmentConfig(jitter_p=0.0, grayscale_p=0.0, blur_p=0.0),
}


def preset(name: str) -> AugmentConfig:
    """The preset called ``name``; UsageError naming the choices otherwise."""
    if name not in PRESETS:
        raise UsageError(f"unknown augmentation preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]


def blur_kernel_size(image_size: int) -> int:
    k = max(3, int(round(image_size * 0.1)))
    return k if k % 2 == 1 else k + 1


def gray(x: torch.Tensor) -> torch.Tensor:
    """(N, 3, H, W) RGB -> (N, 1, H, W) luma."""
    r, g, b = x.unbind(dim=1)
    return (_GRAY[0] * r + _GRAY[1] * g + _GRAY[2] * b).unsqueeze(1)


def rgb_to_hsv(x: torch.Tensor) -> torch.Tensor:
    r, g, b = x.unbind(dim=1)
    maxc, _ = x.max(dim=1)
    minc, _ = x.min(dim=1)
    delta = maxc - minc
    safe = torch.where(delta > 0, delta, torch.ones_like(delta))
    s = torch.where(maxc > 0, delta / torch.where(maxc > 0, maxc, torch.ones_like(maxc)),
                    torch.zeros_like(maxc))
    h = torch.where(maxc == r, (g - b) / safe,
                    torch.where(maxc == g, 2.0 + (b - r) / safe, 4.0 + (r - g) / safe))
    h = torch.where(delta > 0, (h / 6.0) % 1.0, torch.zeros_like(h))
    return torch.stack([h, s, maxc], dim=1)


def hsv_to_rgb(x: torch.Tensor) -> torch.Tensor:
    h, s, v = x.unbind(dim=1)
    n = (5.0 - 2.0 * torch.arange(3, device=x.device, dtype=x.dtype)).view(1, 3, 1, 1)  # 5, 3, 1
    k = (n + h.unsqueeze(1) * 6.0) % 6.0
    ramp = torch.clamp(torch.minimum(k, 4.0 - k), 0.0, 1.0)
    return v.unsqueeze(1) - v.unsqueeze(1) * s.unsqueeze(1) * ramp


def _uniform(n: int, lo: float, hi: float, gen: torch.Generator, device: torch.device) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=gen, device=device)


class BatchAugment:
    """``aug(images_uint8, generator)`` -> one augmented, normalised view of the batch."""

    def __init__(self, config: AugmentConfig | str, mean: Sequence[float], std: Sequence[float],
                 image_size: int):
        if isinstance(config, str):
            config = preset(config)
        self.config = config
        self.mean = [float(m) for m in mean]
        self.std = [float(s) for s in std]
        self.image_size = int(image_size)
        self.blur_kernel = blur_kernel_size(self.image_size)
        self._norm: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}

    # -- parameters ----------------------------------------------------------------------
    def sample(self, n: int, gen: torch.Generator, device: torch.device | str) -> dict[str, torch.Tensor]:
        """Per-sample parameters, always drawn in the same order and amount (determinism)."""
        c, dev = self.config, torch.device(device)
        b, ct, sat, hue = c.jitter
        p: dict[str, torch.Tensor] = {}
        if c.crop_scale is not None:
            area = _uniform(n, *c.crop_scale, gen, dev)
            log_r = _uniform(n, math.log(c.crop_ratio[0]), math.log(c.crop_ratio[1]), gen, dev)
            # the aspect ratio is clamped to what fits the drawn area (w, h <= 1), keeping the area
            ratio = torch.minimum(torch.maximum(torch.exp(log_r), area), 1.0 / area)
            w = torch.sqrt(area * ratio).clamp(max=1.0)
            h = torch.sqrt(area / ratio).clamp(max=1.0)
            p["crop_w"], p["crop_h"] = w, h
            p["crop_x"] = torch.rand(n, generator=gen, device=dev) * (1.0 - w)  # left, fraction
            p["crop_y"] = torch.rand(n, generator=gen, device=dev) * (1.0 - h)
        p["jitter"] = torch.rand(n, generator=gen, device=dev) < c.jitter_p
        p["brightness"] = _uniform(n, max(0.0, 1 - b), 1 + b, gen, dev)
        p["contrast"] = _uniform(n, max(0.0, 1 - ct), 1 + ct, gen, dev)
        p["saturation"] = _uniform(n, max(0.0, 1 - sat), 1 + sat, gen, dev)
        p["hue"] = _uniform(n, -hue, hue, gen, dev)
        p["grayscale"] = torch.rand(n, generator=gen, device=dev) < c.grayscale_p
        p["blur"] = torch.rand(n, generator=gen, device=dev) < c.blur_p
        p["sigma"] = _uniform(n, *c.blur_sigma, gen, dev)
        if c.shuffle_p > 0:  # drawn last and only when on: the other presets' draws are unchanged
            p["shuffle"] = torch.rand(n, generator=gen, device=dev) < c.shuffle_p
            p["order"] = torch.randint(1, len(CHANNEL_ORDERS), (n,), generator=gen, device=dev)
        return p

    # -- ops -------------------------------------------------------------------------------
    def crop(self, x: torch.Tensor, p: dict[str, torch.Tensor]) -> torch.Tensor:
        n = x.shape[0]
        w, h = p["crop_w"], p["crop_h"]
        cx = (p["crop_x"] + w / 2) * 2 - 1
        cy = (p["crop_y"] + h / 2) * 2 - 1
        theta = torch.zeros(n, 2, 3, device=x.device, dtype=x.dtype)
        theta[:, 0, 0], theta[:, 0, 2] = w, cx
        theta[:, 1, 1], theta[:, 1, 2] = h, cy
        grid = F.affine_grid(theta, list(x.shape), align_corners=False)
        return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)

    @staticmethod
    def color_jitter(x: torch.Tensor, brightness: torch.Tensor, contrast: torch.Tensor,
                     saturation: torch.Tensor, hue: torch.Tensor) -> torch.Tensor:
        v = lambda t: t.view(-1, 1, 1, 1)  # noqa: E731
        x = (x * v(brightness)).clamp_(0, 1)
        m = gray(x).mean(dim=(1, 2, 3), keepdim=True)
        x = (v(contrast) * x + (1 - v(contrast)) * m).clamp_(0, 1)
        x = (v(saturation) * x + (1 - v(saturation)) * gray(x)).clamp_(0, 1)
        hsv = rgb_to_hsv(x)
        hsv[:, 0] = (hsv[:, 0] + hue.view(-1, 1, 1)) % 1.0
        return hsv_to_rgb(hsv).clamp_(0, 1)

    @staticmethod
    def shuffle_channels(x: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
        orders = torch.tensor(CHANNEL_ORDERS, device=x.device)[order]  # (n, 3)
        return x.gather(1, orders[:, :, None, None].expand(-1, -1, x.shape[2], x.shape[3]))

    def blur(self, x: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
        n, c, hh, ww = x.shape
        k = self.blur_kernel
        r = torch.arange(k, device=x.device, dtype=x.dtype) - k // 2
        kern = torch.exp(-(r[None] ** 2) / (2 * sigma.to(x.dtype)[:, None] ** 2))
        kern = (kern / kern.sum(dim=1, keepdim=True)).repeat_interleave(c, dim=0)  # (n*c, k)
        y = F.pad(x.reshape(1, n * c, hh, ww), (k // 2, k // 2, k // 2, k // 2), mode="reflect")
        y = F.conv2d(y, kern.view(n * c, 1, k, 1), groups=n * c)
        y = F.conv2d(y, kern.view(n * c, 1, 1, k), groups=n * c)
        return y.view(n, c, hh, ww)

    def apply(self, images: torch.Tensor, p: dict[str, torch.Tensor],
              dense: bool | None = None) -> torch.Tensor:
        """uint8 (N, S, S, 3) + parameters from :meth:`sample` -> normalised (N, 3, S, S).

        On the CPU each op runs on its selected samples only; on a GPU it runs on the whole
        batch and is blended in with ``torch.where`` (selecting a subset would need the
        host to read the mask, a synchronisation that stalls the queue of kernels).
        """
        x = images.permute(0, 3, 1, 2).float().div_(255.0)  # channels_last strides, NCHW shape
        if "crop_w" in p:
            x = self.crop(x, p)
        ops = (
            ("shuffle", lambda t, i: self.shuffle_channels(t, p["order"][i])),
            ("jitter", lambda t, i: self.color_jitter(t, p["brightness"][i], p["contrast"][i],
                                                      p["saturation"][i], p["hue"][i])),
            ("grayscale", lambda t, i: gray(t).expand(-1, 3, -1, -1)),
            ("blur", lambda t, i: self.blur(t.contiguous(), p["sigma"][i])),
        )
        dense = x.device.type != "cpu" if dense is None else dense
        for name, op in ops:
            if name not in p:
                continue
            mask = p[name]
            if dense:
                x = torch.where(mask.view(-1, 1, 1, 1), op(x, slice(None)), x)
                continue
            idx = mask.nonzero().flatten()
            if idx.numel():
                x[idx] = op(x[idx], idx)
        m, s = self._normalisation(x)
        return x.sub_(m).div_(s)

    def _normalisation(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # cached per device: a host-to-GPU copy every call would synchronise the stream
        key = (x.device, x.dtype)
        if key not in self._norm:
            self._norm[key] = (torch.tensor(self.mean, dtype=x.dtype).view(1, 3, 1, 1).to(x.device),
                               torch.tensor(self.std, dtype=x.dtype).view(1, 3, 1, 1).to(x.device))
        return self._norm[key]

    def __call__(self, images: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
        return self.apply(images, self.sample(images.shape[0], gen, images.device))
