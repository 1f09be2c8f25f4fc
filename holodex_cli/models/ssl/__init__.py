"""Self-supervised methods, one module each, behind a registry keyed by name."""

from __future__ import annotations

from typing import Any

from torch import nn

from holodex_cli.errors import UsageError
from holodex_cli.models.ssl.base import SSLMethod
from holodex_cli.models.ssl.byol import BYOL
from holodex_cli.models.ssl.mocov3 import MoCoV3
from holodex_cli.models.ssl.simclr import SimCLR
from holodex_cli.models.ssl.vicreg import VICReg

METHODS: dict[str, type[SSLMethod]] = {m.name: m for m in (BYOL, SimCLR, VICReg, MoCoV3)}


def build_method(name: str, backbone: nn.Module, options: dict[str, Any] | None = None) -> SSLMethod:
    """The method ``name`` around ``backbone``; ``options`` override the paper defaults."""
    if name not in METHODS:
        raise UsageError(f"unknown algorithm {name!r}; choose one of {', '.join(METHODS)}")
    cls = METHODS[name]
    known = cls.options()
    unknown = sorted(set(options or {}) - set(known))
    if unknown:
        raise UsageError(f"{name} has no option(s) {', '.join(unknown)}; its options: "
                         + ", ".join(f"{k}={v}" for k, v in known.items()))
    return cls(backbone, **(options or {}))


__all__ = ["METHODS", "SSLMethod", "build_method", "BYOL", "SimCLR", "VICReg", "MoCoV3"]
