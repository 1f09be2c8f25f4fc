"""The interface every self-supervised method implements, and the backbone+head pair."""

from __future__ import annotations

import inspect
from typing import Any, ClassVar

import torch
from torch import nn


class Projected(nn.Module):
    """``head(backbone(x))``: an online (or target) branch of a two-view method."""

    def __init__(self, backbone: nn.Module, head: nn.Module):
        super().__init__()
        self.backbone = backbone
        self.head = head

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(x))


class SSLMethod(nn.Module):
    """A two-view SSL objective around a backbone.

    ``forward(view1, view2)`` returns the scalar fp32 loss of the batch (views are normalised
    float images, (N, 3, S, S)); ``on_step_end`` runs after each optimiser step (momentum
    targets); ``backbone`` is the bare encoder that is saved. Constructor keyword arguments are
    the method's options, with the papers' defaults; :meth:`options` lists them.
    """

    name: ClassVar[str] = ""

    @property
    def backbone(self) -> nn.Module:
        raise NotImplementedError

    def forward(self, view1: torch.Tensor, view2: torch.Tensor) -> torch.Tensor:  # noqa: D102
        raise NotImplementedError

    def on_step_end(self, step: int, total_steps: int) -> None:
        """Called after optimiser step ``step`` (0-based) of ``total_steps``."""

    @classmethod
    def options(cls) -> dict[str, Any]:
        """The method's options and their defaults (``None``: derived from the backbone)."""
        sig = inspect.signature(cls.__init__)
        return {n: p.default for n, p in sig.parameters.items()
                if n not in ("self", "backbone") and p.default is not inspect.Parameter.empty}

    @classmethod
    def head_width_options(cls) -> list[str]:
        """The options that set a projector/predictor width (a quick sweep sets them all alike)."""
        return [k for k in cls.options() if k.endswith("hidden_dim")]

    def resolved_options(self) -> dict[str, Any]:
        """The options as actually used (defaults filled in), for the manifest."""
        return dict(self._resolved)

    def _record(self, **options: Any) -> None:
        self._resolved = options


def feature_dim(backbone: nn.Module) -> int:
    dim = getattr(backbone, "feature_dim", None)
    if not isinstance(dim, int):
        raise ValueError("backbone must expose an integer feature_dim")
    return dim
