"""``PolicyClient``: a served policy (``holodex serve``) with the in-process policy's
``act / reset / explain``.

    from holodex_cli.runtime import PolicyClient
    policy = PolicyClient("tcp://127.0.0.1:5555", session="right-arm", timeout_s=0.5)
    action = policy.act({"cam_1": rgb_uint8}, state)   # same float64 action as Policy.act

A reply that does not come within ``timeout_s`` raises ``PolicyTimeout`` and the socket is
rebuilt (ZeroMQ's "lazy pirate" pattern), so the next call reaches a restarted server. A
request the server refuses raises ValueError with its message. Imports numpy and pyzmq only.
"""

from __future__ import annotations

import uuid
from typing import Any, Mapping

import numpy as np

from holodex_cli.runtime.protocol import decode_reply, encode_request


class PolicyTimeout(TimeoutError):
    """The server did not answer in time (not running, restarting, or busy)."""


class PolicyClient:
    def __init__(self, address: str, *, session: str | None = None, timeout_s: float = 1.0):
        import zmq

        self._zmq = zmq
        self.address, self._timeout_s = address, float(timeout_s)
        self.session = session or uuid.uuid4().hex
        self.context = zmq.Context.instance()
        self.socket = None
        self._connect()

    @property
    def timeout_s(self) -> float:
        return self._timeout_s

    @timeout_s.setter
    def timeout_s(self, value: float) -> None:
        self._timeout_s = float(value)
        self._set_timeouts()

    def _set_timeouts(self) -> None:
        ms = max(1, int(self._timeout_s * 1000))
        self.socket.setsockopt(self._zmq.RCVTIMEO, ms)
        self.socket.setsockopt(self._zmq.SNDTIMEO, ms)

    def _connect(self) -> None:
        if self.socket is not None:
            self.socket.close(linger=0)
        self.socket = self.context.socket(self._zmq.REQ)
        self.socket.setsockopt(self._zmq.LINGER, 0)
        self._set_timeouts()
        self.socket.connect(self.address)

    def _call(self, parts: list[bytes]) -> dict[str, Any]:
        try:
            self.socket.send_multipart(parts)
            out = decode_reply(self.socket.recv_multipart())
        except self._zmq.Again:
            self._connect()  # a REQ socket that missed its reply is stuck: start afresh
            raise PolicyTimeout(f"no reply from the policy server at {self.address} within "
                                f"{self.timeout_s:g} s; is `holodex serve` running there?") from None
        if not out["ok"]:
            raise ValueError(f"the policy server refused the request ({out.get('kind')}): "
                             f"{out.get('error')}")
        return out

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray, *,
            channel_order: str = "RGB") -> np.ndarray:
        parts = encode_request("act", self.session, images, state, channel_order)
        return np.asarray(self._call(parts)["action"], dtype=np.float64)

    def explain(self) -> list[dict[str, Any]]:
        return self._call(encode_request("explain", self.session))["explain"]

    def reset(self) -> None:
        self._call(encode_request("reset", self.session))

    def info(self) -> dict[str, Any]:
        """The served policy's cameras, shapes, joint names, rate and options."""
        return self._call(encode_request("info", self.session))["info"]

    def close(self) -> None:
        if self.socket is not None:
            self.socket.close(linger=0)
            self.socket = None

    def __enter__(self) -> "PolicyClient":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
