"""Crop, resize and normalise in numpy alone: the ONNX backend's image path (no torch).

The same mapping as ``holodex_cli.imageops`` (what ingest and the torch backend use):

* ``crop_resize`` (uint8, antialiased bilinear): torch's native uint8 path, which is Pillow's
  separable fixed-point resampler. Per axis, output pixel i is centred at ``c = s (i + 0.5)``
  (``s`` = in/out) and takes input pixels ``[int(c - r + 0.5), int(c + r + 0.5))`` with
  ``r = max(s, 1)``, weighted by the triangle ``1 - |(j - c + 0.5) / max(s, 1)|``, normalised,
  then scaled to int16 at the largest precision that fits. The horizontal pass runs first and is
  rounded to uint8, then the vertical pass. Each pass is a few float32 matrix products (BLAS),
  one per band of ~16 outputs over just the inputs that band reads (the weight matrix is
  banded: a dense product did ~8x the work at 240 -> 128), whose sums are exact integers
  (pixels split into 4-bit halves where 8 bits could round), so the result equals torch's bit
  for bit whatever the order of the sums.
* ``to_model_input``: ``x / 255`` in float32, the same triangle filter in float when the stored
  size is not the encoder's, then ``(x - mean) / std``: float32 (N, 3, S, S), the same
  operations in the same order as torch's, done in place in one output array.

Imports numpy only.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Sequence

import numpy as np

Crop = tuple[int, int, int, int]  # x, y, w, h in source pixels


@lru_cache(maxsize=32)
def _taps(in_size: int, out_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(out, K) input indices (clamped) and (out, K) float64 weights (zero past each range)."""
    scale = in_size / out_size
    support = max(scale, 1.0)
    inv = 1.0 / support
    starts, weights = [], []
    for i in range(out_size):
        centre = scale * (i + 0.5)
        lo = max(int(centre - support + 0.5), 0)
        hi = min(int(centre + support + 0.5), in_size)
        w = np.array([max(0.0, 1.0 - abs((j - centre + 0.5) * inv)) for j in range(lo, hi)])
        total = w.sum()
        starts.append(lo)
        weights.append(w / total if total != 0 else w)
    k = max(len(w) for w in weights)
    idx = np.zeros((out_size, k), dtype=np.intp)
    wts = np.zeros((out_size, k), dtype=np.float64)
    for i, (lo, w) in enumerate(zip(starts, weights)):
        idx[i] = np.minimum(lo + np.arange(k), in_size - 1)
        wts[i, :len(w)] = w
    return idx, wts


@lru_cache(maxsize=32)
def _int_taps(in_size: int, out_size: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Pillow's int16 weights: the largest precision whose biggest weight still fits 15 bits."""
    idx, wts = _taps(in_size, out_size)
    top = float(wts.max())
    precision = 0
    while precision < 22 and int(0.5 + top * (1 << (precision + 1))) < (1 << 15):
        precision += 1
    v = wts * (1 << precision)
    ints = np.where(v < 0, v - 0.5, v + 0.5).astype(np.int64)
    return idx, ints, precision


BAND = 16  # outputs per block product


@lru_cache(maxsize=32)
def _banded_int(in_size: int, out_size: int) -> tuple[tuple[tuple[int, int, int, int, np.ndarray], ...],
                                                     int, bool]:
    """The int16 weights as float32 block matrices, one per band of ``BAND`` outputs:
    (out_lo, out_hi, in_lo, in_hi, (in_hi - in_lo, out_hi - out_lo) matrix); their precision;
    and whether one float32 product with uint8 pixels is exact (every partial sum, and the sum
    plus the rounding half, an integer below 2**24)."""
    idx, w, precision = _int_taps(in_size, out_size)
    m = np.zeros((out_size, in_size), dtype=np.float64)
    for o in range(out_size):
        np.add.at(m[o], idx[o], w[o])
    exact = float(np.abs(m).sum(axis=1).max()) * 255 + (1 << precision) < 2 ** 24
    bands = []
    for o0 in range(0, out_size, BAND):
        o1 = min(o0 + BAND, out_size)
        cols = np.flatnonzero(np.any(m[o0:o1] != 0, axis=0))
        i0, i1 = (int(cols[0]), int(cols[-1]) + 1) if len(cols) else (0, 1)
        bands.append((o0, o1, i0, i1, np.ascontiguousarray(m[o0:o1, i0:i1].T, dtype=np.float32)))
    return tuple(bands), precision, exact


def _banded_product(x: np.ndarray, bands, out_size: int) -> np.ndarray:
    """(M, in) float32 @ the banded (in, out) weights -> (M, out) float32 (exact integer sums)."""
    acc = np.empty((x.shape[0], out_size), dtype=np.float32)
    for o0, o1, i0, i1, wt in bands:
        np.matmul(x[:, i0:i1], wt, out=acc[:, o0:o1])
    return acc


def _resize_last_axis_uint8(x: np.ndarray, out_size: int) -> np.ndarray:
    """(M, in) uint8 -> (M, out) uint8 along the last axis, in exact integer arithmetic done as
    float32 matrix products (BLAS): split into 4-bit halves when one product could round."""
    bands, precision, exact = _banded_int(x.shape[-1], out_size)
    if exact:  # sums, + the rounding half, / 2**precision and floor: all exact in float32
        acc = _banded_product(x.astype(np.float32), bands, out_size)
        if precision:
            acc += np.float32(1 << (precision - 1))
            acc *= np.float32(2.0 ** -precision)
            np.floor(acc, out=acc)
        return np.clip(acc, 0, 255, out=acc).astype(np.uint8)
    hi, lo = (x >> 4).astype(np.float32), (x & 15).astype(np.float32)
    acc = (_banded_product(hi, bands, out_size).astype(np.int32) * 16
           + _banded_product(lo, bands, out_size).astype(np.int32))
    if precision:
        acc += 1 << (precision - 1)
    acc >>= precision
    return np.clip(acc, 0, 255, out=acc).astype(np.uint8)


def _resize_image_uint8(img: np.ndarray, out_h: int, out_w: int) -> np.ndarray:
    """(H, W, C) uint8: the horizontal pass (rounded to uint8), then the vertical one."""
    h, w, c = img.shape
    x = np.ascontiguousarray(img.transpose(2, 0, 1))  # (C, H, W)
    if w != out_w:
        x = _resize_last_axis_uint8(x.reshape(c * h, w), out_w).reshape(c, h, out_w)
    if h != out_h:
        x = x.transpose(0, 2, 1).reshape(c * out_w, h)  # (C, W', H)
        x = _resize_last_axis_uint8(x, out_h).reshape(c, out_w, out_h).transpose(2, 1, 0)
        return np.ascontiguousarray(x)
    return np.ascontiguousarray(x.transpose(1, 2, 0))


def _resize_axis_float(x: np.ndarray, axis: int, out_size: int) -> np.ndarray:
    idx, w = _taps(x.shape[axis], out_size)
    shape = [1] * x.ndim
    shape[axis] = out_size
    w32 = w.astype(np.float32)
    acc = np.zeros(x.shape[:axis] + (out_size,) + x.shape[axis + 1:], dtype=np.float32)
    for k in range(idx.shape[1]):
        acc += np.take(x, idx[:, k], axis=axis) * w32[:, k].reshape(shape)
    return acc


def crop_resize(images: np.ndarray, crop: Crop | None, size: Sequence[int]) -> np.ndarray:
    """(N, H, W, 3) uint8 -> cropped, resized (N, h, w, 3) uint8, as ``imageops.crop_resize``."""
    arr = images
    if crop is not None:
        x, y, w, h = crop
        if x + w > arr.shape[2] or y + h > arr.shape[1]:
            raise ValueError(f"crop {x},{y},{w},{h} exceeds the image ({arr.shape[2]}x{arr.shape[1]})")
        arr = arr[:, y:y + h, x:x + w]
    out_h, out_w = int(size[0]), int(size[1])
    if arr.shape[1:3] == (out_h, out_w):
        return np.ascontiguousarray(arr)
    return np.stack([_resize_image_uint8(img, out_h, out_w) for img in arr])


def to_model_input(images: np.ndarray, image_size: int | None, mean: Sequence[float],
                   std: Sequence[float]) -> np.ndarray:
    """uint8 (N, H, W, 3) RGB -> normalised float32 (N, 3, S, S), as ``imageops.to_model_input``."""
    n, h, w, c = images.shape
    x = np.empty((n, c, h, w), dtype=np.float32)
    np.copyto(x, images.transpose(0, 3, 1, 2))  # uint8 -> float32 is exact
    x /= np.float32(255.0)
    if image_size is not None:
        if x.shape[3] != image_size:
            x = _resize_axis_float(x, 3, int(image_size))
        if x.shape[2] != image_size:
            x = _resize_axis_float(x, 2, int(image_size))
    x -= np.asarray(mean, dtype=np.float32).reshape(1, -1, 1, 1)
    x /= np.asarray(std, dtype=np.float32).reshape(1, -1, 1, 1)
    return x
