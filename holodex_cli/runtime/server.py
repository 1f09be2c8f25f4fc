"""The policy behind a ZeroMQ REP socket (``holodex serve``); the protocol is in
``holodex_cli.runtime.protocol``.

One request at a time (one robot; several clients queue). Each session id gets its own
policy variant (``VinnPolicy.variant``: its own recency buffer and explain, sharing encoder,
index and tables); at most ``max_sessions`` are kept, the least recently used dropped first.
Every failure of a request becomes an error reply and the loop goes on: a malformed or
oversized request never stops the server. Messages over 4x the request limit are cut by
ZeroMQ itself (``MAXMSGSIZE``: that peer is disconnected, its client times out).
Imports numpy, pyzmq and the runtime only.
"""

from __future__ import annotations

import collections
import copy
import logging
import threading
from dataclasses import dataclass
from typing import Any

from holodex_cli.runtime.protocol import RequestError, decode_request, reply

log = logging.getLogger(__name__)


@dataclass
class ServeConfig:
    """Where and how ``holodex serve`` listens."""

    host: str = "127.0.0.1"  # loopback by default: expose the robot's policy only on purpose
    port: int = 5555
    max_sessions: int = 16
    max_request_bytes: int | None = None  # None: 2x the raw camera images + 64 KiB
    poll_ms: int = 100  # how often the loop checks for a stop request

    def validate(self) -> "ServeConfig":
        if not 0 <= int(self.port) <= 65535:
            raise ValueError(f"port must be 0..65535, got {self.port}")
        if self.max_sessions < 1:
            raise ValueError(f"max_sessions must be >= 1, got {self.max_sessions}")
        return self

    @property
    def address(self) -> str:
        return f"tcp://{self.host}:{self.port}"


def request_limit(policy: Any) -> int:
    raw = sum(h * w * 3 for h, w in policy.camera_shapes.values())
    return 2 * raw + 65536


class PolicyServer:
    """``serve_forever`` answers requests until ``stop()`` (or KeyboardInterrupt)."""

    def __init__(self, policy: Any, config: ServeConfig | None = None):
        import zmq

        self.policy, self.config = policy, (config or ServeConfig()).validate()
        self.limit = int(self.config.max_request_bytes or request_limit(policy))
        self.sessions: collections.OrderedDict[str, Any] = collections.OrderedDict()
        self._stop = threading.Event()
        self.context = zmq.Context.instance()
        self.socket = self.context.socket(zmq.REP)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.setsockopt(zmq.MAXMSGSIZE, 4 * self.limit)
        if self.config.port == 0:
            port = self.socket.bind_to_random_port(f"tcp://{self.config.host}")
            self.address = f"tcp://{self.config.host}:{port}"
        else:
            self.socket.bind(self.config.address)
            self.address = self.config.address
        self.requests = 0

    def session(self, name: str) -> Any:
        if name in self.sessions:
            self.sessions.move_to_end(name)
            return self.sessions[name]
        p = self.policy.variant() if hasattr(self.policy, "variant") else copy.copy(self.policy)
        p.reset()
        self.sessions[name] = p
        while len(self.sessions) > self.config.max_sessions:
            self.sessions.popitem(last=False)
        return p

    def handle(self, parts: list[bytes]) -> list[bytes]:
        size = sum(len(p) for p in parts)
        if size > self.limit:
            return reply(ok=False, kind="request",
                         error=f"request of {size} bytes exceeds this server's limit of {self.limit}")
        try:
            header, images = decode_request(parts)
            p = self.session(header["session"])
            op = header["op"]
            if op == "act":
                action = p.act(images, header.get("state"),
                               channel_order=header.get("channel_order", "RGB"))
                return reply(ok=True, action=action.tolist())
            if op == "reset":
                p.reset()
                return reply(ok=True)
            if op == "explain":
                return reply(ok=True, explain=p.explain())
            return reply(ok=True, info=p.describe())
        except RequestError as e:
            return reply(ok=False, kind="request", error=str(e))
        except ValueError as e:
            return reply(ok=False, kind="input", error=str(e))
        except Exception as e:  # noqa: BLE001 - one bad request must not stop the robot's server
            log.exception("request failed")
            return reply(ok=False, kind="internal", error=f"{e.__class__.__name__}: {e}")

    def serve_forever(self) -> None:
        import zmq

        poller = zmq.Poller()
        poller.register(self.socket, zmq.POLLIN)
        try:
            while not self._stop.is_set():
                if not poller.poll(self.config.poll_ms):
                    continue
                parts = self.socket.recv_multipart(copy=True)
                answer = self.handle(parts)
                self.requests += 1  # before the reply: a client that has it sees it counted
                self.socket.send_multipart(answer)
        finally:
            self.socket.close(linger=0)

    def stop(self) -> None:
        self._stop.set()
