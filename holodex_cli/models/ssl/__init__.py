"""Self-supervised methods, one module each, behind a lazy registry keyed by name.

Adding a method is one module here (an :class:`SSLMethod` subclass) plus one line in
``METHODS``: train-encoder, quickstart and ablate accept it, their help lists it, and reports
name it by its label. Importing this package imports no torch; a method's module is imported
when the method is asked for.

``BASELINES`` holds the encoders that are chosen like a method (``algo``) but trained by none:
``random``, the untrained encoder (:mod:`holodex_cli.models.ssl.random_init`), the floor an SSL
method must beat. :func:`encoder_algos` is what ``--algo`` / ``--algos`` accept; ``METHODS``
stays the SSL methods only (``ablate``'s default grid, ``--head-dim``).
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


RANDOM = "random"  # the untrained encoder: seeded initialisation, no training

# name -> its backbone builder and how reports name it; chosen by ``algo`` like a method
BASELINES: dict[str, MethodEntry] = {
    RANDOM: MethodEntry("holodex_cli.models.ssl.random_init:random_init_backbone",
                        "random-init encoder"),
}


def method_names() -> list[str]:
    return list(METHODS)


def encoder_algos() -> list[str]:
    """What ``algo`` may be: every SSL method, then the untrained baselines."""
    return [*METHODS, *BASELINES]


def method_label(name: str) -> str:
    entry = METHODS.get(name) or BASELINES.get(name)
    return entry.label if entry else name


def method_class(name: str) -> type["SSLMethod"]:
    """The class registered as ``name`` (its module is imported now)."""
    if name in BASELINES:
        raise UsageError(f"{name!r} is the untrained encoder, not an SSL method: it has no "
                         f"loss and no options")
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


__all__ = ["BASELINES", "METHODS", "MethodEntry", "RANDOM", "SSLMethod", "build_method",
           "encoder_algos", "method_class", "method_label", "method_names"]
