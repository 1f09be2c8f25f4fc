"""Image backbones: (N, 3, H, W) normalised float -> (N, feature_dim) pooled features.

torchvision ResNets with the classifier removed (512-d for resnet18/34, 2048-d for resnet50),
and a small CNN for quick runs and tests. Weights are never downloaded: start from scratch or
from a local torchvision-format weights file (``load_pretrained``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from torch import nn

from holodex_cli.errors import InputError, UsageError


class SmallCNN(nn.Module):
    """Four stride-2 conv blocks and global average pooling: fast enough for CPU tests."""

    def __init__(self, width: int = 32, feature_dim: int = 128, grid: int = 1):
        super().__init__()
        chans = [3, width, width * 2, width * 4, feature_dim]
        layers: list[nn.Module] = []
        for cin, cout in zip(chans[:-1], chans[1:]):
            layers += [nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False),
                       nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]
        self.features = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(grid)
        self.feature_dim = feature_dim * grid * grid

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.flatten(self.pool(self.features(x)), 1)


def _resnet(name: str) -> Callable[[], nn.Module]:
    def build() -> nn.Module:
        import torchvision

        net = getattr(torchvision.models, name)(weights=None)
        dim = net.fc.in_features
        net.fc = nn.Identity()
        net.feature_dim = dim
        return net

    return build


BACKBONES: dict[str, Callable[[], nn.Module]] = {
    "resnet18": _resnet("resnet18"),
    "resnet34": _resnet("resnet34"),
    "resnet50": _resnet("resnet50"),
    "small": SmallCNN,
    # pooled to a 2 x 2 grid instead of one vector: keeps where things are in the image (which
    # way the object points), which global pooling averages away
    "small-spatial": lambda: SmallCNN(grid=2),
}


def build_backbone(arch: str) -> nn.Module:
    """A freshly initialised backbone; ``module.feature_dim`` is its output width."""
    if arch not in BACKBONES:
        raise UsageError(f"unknown backbone {arch!r}; choose one of {', '.join(BACKBONES)}")
    return BACKBONES[arch]()


def load_pretrained(backbone: nn.Module, path: str | Path) -> None:
    """Load a local torchvision-format state dict strictly (a classifier ``fc.*`` is ignored).

    Mismatched keys are an error that names them, never a silent partial load.
    """
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the user's input error
        raise InputError(f"cannot read weights: {e}", path=path) from None
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise InputError("not a state dict", path=path)
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    expected = set(backbone.state_dict())
    missing = sorted(expected - set(state))
    unexpected = sorted(set(state) - expected)
    if missing or unexpected:
        def show(keys: list[str]) -> str:
            return ", ".join(keys[:5]) + (f" (+{len(keys) - 5} more)" if len(keys) > 5 else "")

        parts = []
        if missing:
            parts.append(f"missing keys: {show(missing)}")
        if unexpected:
            parts.append(f"unexpected keys: {show(unexpected)}")
        raise InputError("weights do not match the backbone; " + "; ".join(parts), path=path)
    try:
        backbone.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise InputError(f"weights do not match the backbone: {str(e).splitlines()[0]}", path=path) from None
