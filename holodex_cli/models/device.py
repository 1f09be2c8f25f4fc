"""The one torch device resolver (training, index building)."""

from __future__ import annotations

import torch

from holodex_cli.errors import UsageError

DEVICES = ("auto", "cpu", "cuda", "mps")


def _mps_available() -> bool:
    return bool(getattr(torch.backends, "mps", None) and torch.backends.mps.is_available())


def resolve_device(name: str) -> torch.device:
    """``auto`` -> cuda, else mps, else cpu (the first available); ``cpu``, ``cuda``, ``cuda:N``
    and ``mps`` are checked for availability. Anything else is a UsageError."""
    if name == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if _mps_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError, TypeError):
        dev = None
    if dev is None or dev.type not in DEVICES:
        raise UsageError(f"unknown device {name!r}; choose one of {', '.join(DEVICES)} (or cuda:N)")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"`device` {name}: no CUDA device is available; use `device` cpu")
    if dev.type == "mps" and not _mps_available():
        raise UsageError(f"`device` {name}: MPS is not available; use `device` cpu")
    return dev
