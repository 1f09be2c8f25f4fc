"""Self-supervised methods, one module each, behind a lazy registry keyed by name.

Adding a method is one module here (an :class:`SSLMethod` subclass) plus one line in
``METHODS``: train-encoder, quickstart and ablate accept it, their help lists it, and reports
name it by its label. Importing this package imports no torch; a method's module is imported
when the method is asked for.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

from holodex_cli.errors import UsageError
from holodex_cli.registry import load

if TYPE_CHECKING:
    from torch import nn

    from holodex_cli.models.ssl.base import SSLMethod


class MethodEntry(NamedTuple):
    target: str  # "module:class"
    label: str  # the name reports print


# name -> where its class lives and how reports name it; this order is the reports' and --help's
METHODS: dict[str, MethodEntry] = {
    "byol": MethodEntry("holodex_cli.models.ssl.byol:BYOL", "BYOL"),
    "simclr": MethodEntry("holodex_cli.models.ssl.simclr:SimCLR", "SimCLR"),
    "vicreg": MethodEntry("holodex_cli.models.ssl.vicreg:VICReg", "VICReg"),
    "mocov3": MethodEntry("holodex_cli.models.ssl.mocov3:MoCoV3", "MoCo v3"),
}


def method_names() -> list[str]:
    return list(METHODS)


def method_label(name: str) -> str:
    return METHODS[name].label if name in METHODS else name


def method_class(name: str) -> type["SSLMethod"]:
    """The class registered as ``name`` (its module is imported now)."""
    if name not in METHODS:
        raise UsageError(f"unknown algorithm {name!r}; choose one of {', '.join(METHODS)}")
    return load(METHODS[name].target)


def build_method(name: str, backbone: "nn.Module", options: dict[str, Any] | None = None) -> "SSLMethod":
    """The method ``name`` around ``backbone``; ``options`` override the paper defaults."""
    cls = method_class(name)
    known = cls.options()
    unknown = sorted(set(options or {}) - set(known))
    if unknown:
        raise UsageError(f"{name} has no option(s) {', '.join(unknown)}; its options: "
                         + ", ".join(f"{k}={v}" for k, v in known.items()))
    return cls(backbone, **(options or {}))


def __getattr__(name: str) -> Any:
    """``SSLMethod`` and the registered classes by their class names, imported when asked for."""
    if name == "SSLMethod":
        from holodex_cli.models.ssl.base import SSLMethod

        return SSLMethod
    for key, entry in METHODS.items():
        if entry.target.rsplit(":", 1)[1] == name:
            return method_class(key)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["METHODS", "MethodEntry", "SSLMethod", "build_method", "method_class", "method_label",
           "method_names"]
