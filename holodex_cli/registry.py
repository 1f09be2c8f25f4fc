"""Lazy registries: a name maps to ``"module:attribute"``, imported only when it is asked for.

SSL methods, sim tasks, recording readers and detectors, and policy types are all such maps, so
a new one is a module plus a line, and listing names imports nothing heavy. Stdlib only (the
runtime uses it).
"""

from __future__ import annotations

import importlib
from typing import Any


def load(target: str) -> Any:
    """The attribute named by ``"package.module:attribute"``, importing its module now."""
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)
