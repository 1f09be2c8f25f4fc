import struct

import cv2
import numpy as np
import pytest

from holodex_cli.io.images import (ImageDecodeError, compressed_kind, decode_compressed, decode_image,
                                   decode_raw, image_encoding, is_depth, to_depth_mm, to_rgb)
from holodex_cli.io.messages import COMPRESSED_IMAGE, RAW_IMAGE, ImageMessage

H, W = 5, 7


@pytest.fixture
def rgb():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def _padded(px: np.ndarray, pad: int) -> tuple[bytes, int]:
    rows = np.ascontiguousarray(px).reshape(px.shape[0], -1).view(np.uint8)
    rows = np.concatenate([rows, np.full((rows.shape[0], pad), 99, np.uint8)], axis=1)
    return rows.tobytes(), rows.shape[1]


@pytest.mark.parametrize("pad", [0, 5])
@pytest.mark.parametrize("encoding,make", [
    ("rgb8", lambda c: c),
    ("bgr8", lambda c: c[..., ::-1]),
    ("8UC3", lambda c: c[..., ::-1]),
    ("rgba8", lambda c: np.dstack([c, np.full(c.shape[:2], 9, np.uint8)])),
    ("bgra8", lambda c: np.dstack([c[..., ::-1], np.full(c.shape[:2], 9, np.uint8)])),
])
def test_colour_raw_encodings_become_rgb(rgb, encoding, make, pad):
    data, step = _padded(make(rgb), pad)
    out = to_rgb(decode_raw(data, W, H, encoding, step))
    np.testing.assert_array_equal(out, rgb)


def test_mono_encodings(rgb):
    grey = rgb[..., 0]
    data, step = _padded(grey, 3)
    np.testing.assert_array_equal(to_rgb(decode_raw(data, W, H, "mono8", step)), np.dstack([grey] * 3))
    mono16 = grey.astype(np.uint16) * 256 + 17
    out = to_rgb(decode_raw(mono16.astype("<u2").tobytes(), W, H, "mono16", 2 * W))
    np.testing.assert_array_equal(out, np.dstack([grey] * 3))  # keeps the high byte


@pytest.mark.parametrize("bigendian", [False, True])
def test_depth_16uc1_is_millimetres(bigendian):
    mm = np.arange(H * W, dtype=np.uint16).reshape(H, W) * 100 + 3
    data, step = _padded(mm.astype(">u2" if bigendian else "<u2"), 4)
    out = to_depth_mm(decode_raw(data, W, H, "16UC1", step, is_bigendian=bigendian))
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, mm)


def test_depth_32fc1_metres_to_millimetres():
    m = np.array([[0.5, 1.2344, np.nan, -1.0, 70.0, np.inf, 0.0]], np.float32)
    out = to_depth_mm(decode_raw(m.astype("<f4").tobytes(), 7, 1, "32FC1"))
    assert out.tolist() == [[500, 1234, 0, 0, 65535, 0, 0]]


def test_jpeg_and_png_by_magic_bytes_not_format(rgb):
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    png = cv2.imencode(".png", bgr)[1].tobytes()
    np.testing.assert_array_equal(decode_compressed(png, "jpeg"), rgb)  # format string lies
    flat = np.zeros((16, 16, 3), np.uint8)
    flat[:] = (200, 40, 90)  # RGB
    jpg = cv2.imencode(".jpg", flat[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 98])[1].tobytes()
    out = decode_compressed(jpg, "png")
    assert np.abs(out.astype(int) - flat).max() <= 3
    assert compressed_kind(jpg) == "jpeg" and compressed_kind(png) == "png"


def test_png_grey_16bit_and_rgba(rgb):
    mm = (np.arange(H * W, dtype=np.uint16).reshape(H, W) * 997) % 60000
    np.testing.assert_array_equal(decode_compressed(cv2.imencode(".png", mm)[1].tobytes()), mm)
    bgra = np.dstack([rgb[..., ::-1], np.full((H, W), 128, np.uint8)])
    np.testing.assert_array_equal(to_rgb(decode_compressed(cv2.imencode(".png", bgra)[1].tobytes())), rgb)


def test_compressed_depth_16_and_32():
    mm = np.full((H, W), 1234, np.uint16)
    body = cv2.imencode(".png", mm)[1].tobytes()
    data = struct.pack("<iff", 0, 0.0, 0.0) + body
    msg = ImageMessage(None, COMPRESSED_IMAGE, data, format="16UC1; compressedDepth")
    assert compressed_kind(data) == "compressedDepth" and is_depth(msg)
    np.testing.assert_array_equal(to_depth_mm(decode_image(msg)), mm)
    assert image_encoding(msg) == "16UC1; compressedDepth"
    a, b = 60000.0, 0.0  # inverse depth: v = a / d + b
    v = np.full((H, W), round(a / 1.5 + b), np.uint16)
    v[0, 0] = 0  # no reading
    data32 = struct.pack("<iff", 0, a, b) + cv2.imencode(".png", v)[1].tobytes()
    out = to_depth_mm(decode_compressed(data32, "32FC1; compressedDepth png"))
    assert out[0, 0] == 0 and (out.ravel()[1:] == 1500).all()


def test_yuv_and_nv12_decode_to_rgb():
    grey = np.full((4, 6), 128, np.uint8)
    uyvy = np.empty((4, 12), np.uint8)
    uyvy[:, 0::2] = 128  # U/V neutral
    uyvy[:, 1::2] = 128  # Y
    out = decode_raw(uyvy.tobytes(), 6, 4, "uyvy", 12)
    assert out.shape == (4, 6, 3) and np.abs(out.astype(int) - 128).max() <= 2
    nv12 = np.concatenate([grey, np.full((2, 6), 128, np.uint8)])
    out = decode_raw(nv12.tobytes(), 6, 4, "nv12", 6)
    assert out.shape == (4, 6, 3) and np.abs(out.astype(int) - 128).max() <= 2


def test_raw_message_round_trip_through_decode_image(rgb):
    msg = ImageMessage(1, RAW_IMAGE, rgb[..., ::-1].tobytes(), width=W, height=H, encoding="bgr8", step=3 * W)
    np.testing.assert_array_equal(to_rgb(decode_image(msg)), rgb)
    assert not is_depth(msg) and image_encoding(msg) == "bgr8"


def test_bad_images_raise_clear_errors():
    with pytest.raises(ImageDecodeError, match="unsupported raw image encoding 'bayer_rggb8'"):
        decode_raw(b"\0" * 100, 5, 5, "bayer_rggb8")
    with pytest.raises(ImageDecodeError, match="needs 105 bytes, message has 50"):
        decode_raw(b"\0" * 50, 7, 5, "rgb8")
    with pytest.raises(ImageDecodeError, match="step 10 < width"):
        decode_raw(b"\0" * 500, 7, 5, "rgb8", step=10)
    with pytest.raises(ImageDecodeError, match="neither JPEG nor PNG"):
        decode_compressed(b"GIF89a....", "gif")
    with pytest.raises(ImageDecodeError, match="corrupt jpeg"):
        decode_compressed(b"\xff\xd8\xff" + b"\0" * 20, "jpeg")
    with pytest.raises(ImageDecodeError, match="is depth, not colour"):
        to_rgb(np.zeros((2, 2), np.float32))
    with pytest.raises(ImageDecodeError, match="is not depth"):
        to_depth_mm(np.zeros((2, 2), np.uint8))
