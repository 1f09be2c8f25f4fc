"""The wire format of ``holodex serve``: ZeroMQ REQ -> REP, one request, one reply.

A request is a multipart message: frame 0 a UTF-8 JSON header, then one frame per image with
its raw bytes (C order, ``shape`` as given, uint8)::

    {"v": 1, "op": "act", "session": "arm-1", "state": [16 numbers], "channel_order": "RGB",
     "images": [{"camera": "cam_1", "shape": [240, 320, 3], "dtype": "uint8"}]}
    {"v": 1, "op": "reset" | "explain" | "info", "session": "arm-1"}

The reply is one frame of UTF-8 JSON: ``{"ok": true, "action": [...]}`` (float64 values as
JSON numbers, which round-trip exactly), ``{"ok": true, "explain": [...]}``, ``{"ok": true}``
(reset), ``{"ok": true, "info": {...}}`` (cameras, shapes, joint names, rate, options), or
``{"ok": false, "kind": "request" | "input" | "internal", "error": "one line"}``: "request" is a
malformed or oversized message, "input" what ``Policy.act`` refuses (wrong shape, NaN state).

Each ``session`` (any string up to 128 characters) has its own recency buffer and explain;
the server serves one request at a time, so several clients queue. Stdlib and numpy only.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

import numpy as np

VERSION = 1
OPS = ("act", "reset", "explain", "info")
MAX_SESSION = 128


class RequestError(ValueError):
    """A request that does not follow the protocol (the reply's kind "request")."""


def encode_request(op: str, session: str, images: Mapping[str, np.ndarray] | None = None,
                   state: Any = None, channel_order: str = "RGB") -> list[bytes]:
    header: dict[str, Any] = {"v": VERSION, "op": op, "session": session}
    frames: list[bytes] = []
    if op == "act":
        if not isinstance(images, Mapping):
            raise ValueError(f"images must be a dict of camera name -> HxWx3 uint8 array, got "
                             f"{type(images).__name__}")
        header["images"] = []
        for cam, img in images.items():
            if not isinstance(img, np.ndarray):
                raise ValueError(f"camera {cam!r}: image must be a numpy array, got {type(img).__name__}")
            header["images"].append({"camera": str(cam), "shape": list(img.shape),
                                     "dtype": str(img.dtype)})
            frames.append(np.ascontiguousarray(img).tobytes())
        try:
            header["state"] = np.asarray(state, dtype=np.float64).tolist()
        except (TypeError, ValueError):
            raise ValueError(f"state must be numbers, got {type(state).__name__}") from None
        header["channel_order"] = channel_order
    return [json.dumps(header).encode()] + frames


def decode_request(parts: list[bytes]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(header, images) of a request; RequestError naming what is wrong."""
    try:
        header = json.loads(parts[0].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, IndexError):
        raise RequestError("frame 0 is not a UTF-8 JSON header") from None
    if not isinstance(header, dict):
        raise RequestError("the header must be a JSON object")
    if header.get("v") != VERSION:
        raise RequestError(f"protocol version {header.get('v')!r}; this server speaks {VERSION}")
    if header.get("op") not in OPS:
        raise RequestError(f"op {header.get('op')!r} is not one of {', '.join(OPS)}")
    session = header.get("session")
    if not isinstance(session, str) or not 0 < len(session) <= MAX_SESSION:
        raise RequestError(f"session must be a string of 1 to {MAX_SESSION} characters")
    images: dict[str, np.ndarray] = {}
    if header["op"] != "act":
        if len(parts) != 1:
            raise RequestError(f"{header['op']} takes no image frames, got {len(parts) - 1}")
        return header, images
    specs = header.get("images")
    if not isinstance(specs, list) or len(specs) != len(parts) - 1:
        raise RequestError(f"the header lists {len(specs) if isinstance(specs, list) else 'no'} "
                           f"images but {len(parts) - 1} image frames follow")
    for spec, data in zip(specs, parts[1:]):
        try:
            cam, shape, dtype = str(spec["camera"]), [int(s) for s in spec["shape"]], spec["dtype"]
        except (TypeError, KeyError, ValueError):
            raise RequestError("each image needs camera, shape and dtype") from None
        if dtype != "uint8" or len(shape) != 3 or min(shape) < 1:
            raise RequestError(f"camera {cam!r}: images must be HxWx3 uint8, got {dtype} {shape}")
        if int(np.prod(shape)) != len(data):
            raise RequestError(f"camera {cam!r}: shape {shape} needs {int(np.prod(shape))} bytes, "
                               f"the frame has {len(data)}")
        images[cam] = np.frombuffer(data, dtype=np.uint8).reshape(shape)
    return header, images


def reply(**fields: Any) -> list[bytes]:
    return [json.dumps(fields).encode()]


def decode_reply(parts: list[bytes]) -> dict[str, Any]:
    try:
        out = json.loads(parts[0].decode("utf-8"))
    except (UnicodeDecodeError, ValueError, IndexError):
        raise RequestError("the server's reply is not UTF-8 JSON") from None
    if not isinstance(out, dict) or "ok" not in out:
        raise RequestError("the server's reply has no 'ok'")
    return out
