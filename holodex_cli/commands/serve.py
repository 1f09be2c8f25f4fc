"""``holodex serve``: a policy bundle behind a ZeroMQ request/response socket.

    holodex serve policy/                       # tcp://127.0.0.1:5555, ONNX backend if installed
    holodex serve policy/ --host 0.0.0.0 --port 6000 --backend torch

Ctrl-C or SIGTERM stops it: one line ("stopped (SIGINT) after N requests"), exit 0.
Clients: ``holodex_cli.runtime.PolicyClient`` or any ZeroMQ REQ socket speaking
``holodex_cli.runtime.protocol`` (README, "Serving a policy").
"""

from __future__ import annotations

from pathlib import Path

import typer

from holodex_cli.commands._flags import speaks_flags
from holodex_cli.extras import install_hint


def register(app: typer.Typer) -> None:
    @app.command("serve")
    @speaks_flags()
    def serve(
        policy: Path = typer.Argument(..., help="Policy bundle directory (from export)."),
        host: str = typer.Option("127.0.0.1", "--host", help="Interface to listen on (0.0.0.0: every one)."),
        port: int = typer.Option(5555, "--port", help="TCP port (0: any free one, printed)."),
        backend: str = typer.Option("auto", "--backend", help="onnx, torch or auto (onnx when installed)."),
        threads: int = typer.Option(1, "--threads", help="Inference and FAISS threads."),
        precision: str = typer.Option("float32", "--precision", help="Encoder precision: float32, or int8 (bundles exported with --quantize int8; ONNX backend)."),
        max_sessions: int = typer.Option(16, "--max-sessions", help="Client sessions kept (each its own recency buffer)."),
    ) -> None:
        """Serve a policy's act / reset / explain to robot-side clients over ZeroMQ until Ctrl-C."""
        from holodex_cli.commands import _ui
        from holodex_cli.errors import HolodexError, UsageError, interrupt_handled

        try:
            import zmq  # noqa: F401
        except ImportError:
            raise UsageError(f"holodex serve needs pyzmq: {install_hint('serve')}") from None
        from holodex_cli.runtime import Policy
        from holodex_cli.runtime.server import PolicyServer, ServeConfig

        try:
            cfg = ServeConfig(host=host, port=port, max_sessions=max_sessions).validate()
            loaded = Policy.load(policy, backend=backend, threads=threads, precision=precision)
        except HolodexError:
            raise  # a bad bundle: the CLI's input/integrity error
        except ValueError as e:
            raise UsageError(str(e)) from None
        try:
            server = PolicyServer(loaded, cfg)
        except zmq.ZMQError as e:
            raise UsageError(f"cannot listen on {cfg.address}: {e}") from None
        _ui.info(f"serving {loaded.policy_type} policy {policy} ({loaded.runtime.backend} backend, "
                 f"{loaded.runtime.precision}) "
                 f"on {server.address}; Ctrl-C to stop")
        try:
            server.serve_forever()
        except KeyboardInterrupt as e:  # Ctrl-C (or SIGTERM from a service manager): the way to stop it
            import signal

            name = signal.Signals(getattr(e, "signum", signal.SIGINT)).name
            n = server.requests
            _ui.info(f"stopped ({name}) after {n} request{'' if n == 1 else 's'}")
            interrupt_handled()  # a normal stop, not an interrupted command: exit 0 (cli.main)
