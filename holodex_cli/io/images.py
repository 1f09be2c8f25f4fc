"""Pixel decoding of recorded images: raw encodings (honouring ``step``), JPEG/PNG by magic bytes,
``compressedDepth``; colour always comes out RGB, depth always uint16 millimetres.

``decode_image`` returns the native pixels (RGB uint8, grey uint8, 16-bit, or float32 metres);
``to_rgb`` / ``to_depth_mm`` turn them into what a camera or a depth stream stores.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

from holodex_cli.io.messages import COMPRESSED_IMAGE, ImageMessage

JPEG_MAGIC = b"\xff\xd8\xff"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DEPTH_ENCODINGS = ("16UC1", "32FC1")
COMPRESSED_DEPTH_HEADER = 12  # int32 compression format + float32 depthQuantA, depthQuantB


class ImageDecodeError(ValueError):
    """The bytes of one image message cannot be turned into pixels."""


# raw encoding -> (channels, numpy dtype, cv2 conversion to RGB or None)
_RAW = {
    "rgb8": (3, np.uint8, None),
    "bgr8": (3, np.uint8, cv2.COLOR_BGR2RGB),
    "8UC3": (3, np.uint8, cv2.COLOR_BGR2RGB),  # OpenCV's convention
    "rgba8": (4, np.uint8, cv2.COLOR_RGBA2RGB),
    "bgra8": (4, np.uint8, cv2.COLOR_BGRA2RGB),
    "8UC4": (4, np.uint8, cv2.COLOR_BGRA2RGB),
    "mono8": (1, np.uint8, None),
    "8UC1": (1, np.uint8, None),
    "mono16": (1, np.uint16, None),
    "16UC1": (1, np.uint16, None),
    "32FC1": (1, np.float32, None),
}
# packed YUV encodings: (bytes per pixel in a row, cv2 conversion)
_YUV = {
    "uyvy": (2, cv2.COLOR_YUV2RGB_UYVY),
    "yuv422": (2, cv2.COLOR_YUV2RGB_UYVY),
    "yuyv": (2, cv2.COLOR_YUV2RGB_YUY2),
    "yuv422_yuy2": (2, cv2.COLOR_YUV2RGB_YUY2),
}
RAW_ENCODINGS = tuple(_RAW) + tuple(_YUV) + ("nv12",)


def compressed_kind(data: bytes | memoryview | np.ndarray) -> str:
    """``"jpeg"``, ``"png"``, ``"compressedDepth"`` (12-byte header + PNG) or ``"unknown"``."""
    head = bytes(data[:COMPRESSED_DEPTH_HEADER + 8])
    if head.startswith(JPEG_MAGIC):
        return "jpeg"
    if head.startswith(PNG_MAGIC):
        return "png"
    if head[COMPRESSED_DEPTH_HEADER:].startswith(PNG_MAGIC):
        return "compressedDepth"
    return "unknown"


def _rows(data: bytes | memoryview | np.ndarray, height: int, width: int, step: int,
          bytes_per_pixel: int, encoding: str) -> np.ndarray:
    """(height, width * bytes_per_pixel) uint8 view of the pixel rows, dropping row padding."""
    row = width * bytes_per_pixel
    step = step or row
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1).view(np.uint8)
    if height <= 0 or width <= 0:
        raise ImageDecodeError(f"{encoding} image has size {width}x{height}")
    if step < row:
        raise ImageDecodeError(f"{encoding} image: step {step} < width*{bytes_per_pixel} = {row}")
    need = step * (height - 1) + row
    if buf.size < need:
        raise ImageDecodeError(f"{encoding} {width}x{height} image (step {step}) needs {need} bytes, "
                               f"message has {buf.size}")
    if buf.size < step * height:  # last row without padding
        buf = np.concatenate([buf[:need], np.zeros(step * height - need, np.uint8)])
    return buf[:step * height].reshape(height, step)[:, :row]


def decode_raw(data: bytes | memoryview | np.ndarray, width: int, height: int, encoding: str,
               step: int = 0, is_bigendian: bool = False) -> np.ndarray:
    """A raw ``sensor_msgs/Image`` / Foxglove ``RawImage`` -> native pixels (see module doc)."""
    if encoding in _YUV:
        bpp, code = _YUV[encoding]
        return cv2.cvtColor(np.ascontiguousarray(_rows(data, height, width, step, bpp, encoding))
                            .reshape(height, width, 2), code)
    if encoding == "nv12":
        step = step or width
        rows = _rows(data, height * 3 // 2, width, step, 1, encoding)
        return cv2.cvtColor(np.ascontiguousarray(rows), cv2.COLOR_YUV2RGB_NV12)
    if encoding not in _RAW:
        raise ImageDecodeError(f"unsupported raw image encoding {encoding!r} "
                               f"(supported: {', '.join(RAW_ENCODINGS)})")
    channels, dtype, code = _RAW[encoding]
    itemsize = np.dtype(dtype).itemsize
    rows = _rows(data, height, width, step, channels * itemsize, encoding)
    order = ">" if is_bigendian else "<"
    pixels = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(order))
    pixels = pixels.astype(dtype, copy=False)  # native byte order
    pixels = pixels.reshape(height, width, channels) if channels > 1 else pixels.reshape(height, width)
    if code is not None:
        pixels = cv2.cvtColor(pixels, code)
    return pixels


def _decode_compressed_depth(data: bytes | memoryview | np.ndarray, fmt: str) -> np.ndarray:
    head = bytes(data[:COMPRESSED_DEPTH_HEADER])
    _, quant_a, quant_b = struct.unpack("<iff", head)
    png = cv2.imdecode(np.frombuffer(data, np.uint8)[COMPRESSED_DEPTH_HEADER:], cv2.IMREAD_UNCHANGED)
    if png is None or png.dtype != np.uint16 or png.ndim != 2:
        raise ImageDecodeError("compressedDepth image does not hold a 16-bit single-channel PNG")
    if "32FC1" in fmt:  # inverse-depth quantisation: depth = a / (v - b)
        v = png.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            metres = np.where(png > 0, quant_a / (v - quant_b), np.nan).astype(np.float32)
        return metres
    return png


def decode_compressed(data: bytes | memoryview | np.ndarray, fmt: str = "") -> np.ndarray:
    """A ``CompressedImage`` -> native pixels, by magic bytes (the format string is free-form)."""
    kind = compressed_kind(data)
    buf = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1).view(np.uint8)
    if kind == "compressedDepth":
        return _decode_compressed_depth(data, fmt)
    if kind == "jpeg":
        pixels = cv2.imdecode(buf, cv2.IMREAD_COLOR_RGB)
    elif kind == "png":
        pixels = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        if pixels is not None and pixels.ndim == 3:
            pixels = cv2.cvtColor(pixels, cv2.COLOR_BGRA2RGB if pixels.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    else:
        raise ImageDecodeError(f"compressed image (format {fmt!r}) is neither JPEG nor PNG "
                               f"(first bytes {bytes(buf[:4]).hex()})")
    if pixels is None:
        raise ImageDecodeError(f"corrupt {kind} image ({buf.size} bytes)")
    return pixels


def decode_image(msg: ImageMessage) -> np.ndarray:
    if msg.kind == COMPRESSED_IMAGE:
        return decode_compressed(msg.data, msg.format)
    return decode_raw(msg.data, msg.width, msg.height, msg.encoding, msg.step, msg.is_bigendian)


def image_encoding(msg: ImageMessage) -> str:
    """What the message carries, for reports: ``rgb8``, ``jpeg``, ``16UC1; compressedDepth``..."""
    if msg.kind != COMPRESSED_IMAGE:
        return msg.encoding
    kind = compressed_kind(msg.data)
    if kind == "compressedDepth":
        return ("32FC1" if "32FC1" in msg.format else "16UC1") + "; compressedDepth"
    return kind


def is_depth(msg: ImageMessage) -> bool:
    """Whether an image message carries depth (16UC1/32FC1 raw, compressedDepth)."""
    if msg.kind == COMPRESSED_IMAGE:
        return compressed_kind(msg.data) == "compressedDepth" or "compressedDepth" in msg.format
    return msg.encoding in DEPTH_ENCODINGS


def to_rgb(pixels: np.ndarray) -> np.ndarray:
    """Native pixels -> (H, W, 3) uint8 RGB (grey is replicated, 16-bit grey keeps its high byte)."""
    if pixels.dtype == np.uint16:
        pixels = (pixels >> 8).astype(np.uint8)
    elif pixels.dtype != np.uint8:
        raise ImageDecodeError(f"a {pixels.dtype} image is depth, not colour")
    if pixels.ndim == 2:
        return cv2.cvtColor(pixels, cv2.COLOR_GRAY2RGB)
    return pixels


def to_depth_mm(pixels: np.ndarray) -> np.ndarray:
    """Native depth -> (H, W) uint16 millimetres: 16-bit is already mm, float32 is metres.

    Non-finite and negative depths become 0 (no reading); beyond 65.535 m saturates.
    """
    if pixels.ndim != 2:
        raise ImageDecodeError(f"depth must be single-channel, got shape {pixels.shape}")
    if pixels.dtype == np.uint16:
        return pixels
    if pixels.dtype in (np.float32, np.float64):
        mm = np.nan_to_num(pixels.astype(np.float64) * 1000.0, nan=0.0, posinf=0.0, neginf=0.0)
        return np.clip(np.rint(mm), 0, 65535).astype(np.uint16)
    raise ImageDecodeError(f"a {pixels.dtype} image is not depth (expected 16UC1 mm or 32FC1 m)")
