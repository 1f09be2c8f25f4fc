"""Image backbones: (N, 3, H, W) normalised float -> (N, feature_dim) pooled features.

torchvision ResNets with the classifier removed (512-d for resnet18/34, 2048-d for resnet50),
and a small CNN for quick runs and tests. Weights are never downloaded: start from scratch or
from a local torchvision-format weights file (``load_pretrained``).

An input stage (``INPUT_STAGES``) may run first, inside the network, so that training, the
index, the ONNX graph and both runtimes apply it alike: ``standardize`` takes each image's own
mean and spread out of every channel, ``gray`` mixes the channels to one luma-like channel
first. Either removes what a change of light does to the whole frame (a dimmer lamp, a camera's
exposure), which otherwise moves a frame's embedding further than the object's pose does
(docs/results.md 0.3.0). The stage has no weights: the state dict is the backbone's.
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


INPUT_STAGES = ("rgb", "standardize", "gray")
_LUMA = (0.299, 0.587, 0.114)
_VAR_FLOOR = 1e-4  # of a normalised channel: a flat image stays flat instead of amplifying noise


class InputStage(nn.Module):
    """``rgb``: the input unchanged; ``standardize``: each image's channels to zero mean and unit
    spread over the image; ``gray``: a luma mix of the (normalised) channels, standardised the
    same way and repeated on the 3 input channels, so any backbone and its weights take it."""

    def __init__(self, mode: str = "rgb"):
        super().__init__()
        check_input_stage(mode)
        self.mode = mode

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.mode == "rgb":
            return x
        if self.mode == "gray":
            x = (_LUMA[0] * x[:, 0:1] + _LUMA[1] * x[:, 1:2] + _LUMA[2] * x[:, 2:3])
        mean = x.mean(dim=(2, 3), keepdim=True)
        var = (x - mean).pow(2).mean(dim=(2, 3), keepdim=True)
        x = (x - mean) / torch.sqrt(var + _VAR_FLOOR)
        return x.expand(-1, 3, -1, -1) if self.mode == "gray" else x


def check_input_stage(mode: str) -> str:
    if mode not in INPUT_STAGES:
        raise UsageError(f"unknown input stage {mode!r}; choose one of {', '.join(INPUT_STAGES)}")
    return mode


_STAGED: dict[type, type] = {}


def _staged_class(base: type) -> type:
    """``base`` whose forward runs ``self.input_stage`` first (in forward itself, not a hook, so
    torch.fx, torch.export and the ONNX exporter all trace it)."""
    if base not in _STAGED:
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return base.forward(self, self.input_stage(x))

        _STAGED[base] = type(f"Staged{base.__name__}", (base,), {"forward": forward,
                                                                 "__module__": __name__})
    return _STAGED[base]


def build_backbone(arch: str, input_stage: str = "rgb") -> nn.Module:
    """A freshly initialised backbone; ``module.feature_dim`` is its output width.

    A stage other than ``rgb`` is a weightless child module run at the start of forward, so
    the state dict and ``load_pretrained`` are the plain backbone's.
    """
    if arch not in BACKBONES:
        raise UsageError(f"unknown backbone {arch!r}; choose one of {', '.join(BACKBONES)}")
    net = BACKBONES[arch]()
    if check_input_stage(input_stage) != "rgb":
        net.input_stage = InputStage(input_stage)
        net.__class__ = _staged_class(type(net))
    return net


def input_stage_of(backbone: nn.Module) -> str:
    stage = getattr(backbone, "input_stage", None)
    return stage.mode if isinstance(stage, InputStage) else "rgb"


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
