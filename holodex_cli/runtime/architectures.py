"""The encoder architectures the runtime rebuilds in code, and the BatchNorm folding it applies.

Each mirrors the state-dict keys and forward pass of ``holodex_cli.models.backbones``
(torchvision ResNets without their fc, and SmallCNN) without importing torchvision, so a
bundle's bare weights (``encoder/backbone.pt``, tensors only) load strictly into it: nothing
from the bundle is executed. ``build_architecture(encoder.arch)`` names the supported ones.
``BCHeadModule`` does the same for ``holodex_cli.models.bc.BCHead`` (``bc/head.pt``).
Imports torch only.
"""

from __future__ import annotations

from typing import Any

import torch

from holodex_cli.bundle.format import BundleError


def _conv_bn(cin: int, cout: int, k: int, stride: int = 1) -> list[torch.nn.Module]:
    return [torch.nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), torch.nn.BatchNorm2d(cout)]


class _Block(torch.nn.Module):
    def __init__(self, cin: int, planes: int, stride: int, bottleneck: bool):
        super().__init__()
        out = planes * (4 if bottleneck else 1)
        shapes = ([(cin, planes, 1, 1), (planes, planes, 3, stride), (planes, out, 1, 1)] if bottleneck
                  else [(cin, planes, 3, stride), (planes, planes, 3, 1)])
        for i, (a, b, k, s) in enumerate(shapes, 1):
            conv, bn = _conv_bn(a, b, k, s)
            setattr(self, f"conv{i}", conv)
            setattr(self, f"bn{i}", bn)
        self.n = len(shapes)
        self.downsample = (torch.nn.Sequential(*_conv_bn(cin, out, 1, stride))
                           if stride != 1 or cin != out else None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = x
        for i in range(1, self.n + 1):
            y = getattr(self, f"bn{i}")(getattr(self, f"conv{i}")(y))
            y = torch.relu(y) if i < self.n else y
        return torch.relu(y + (x if self.downsample is None else self.downsample(x)))


class _ResNet(torch.nn.Module):
    def __init__(self, blocks: tuple[int, ...], bottleneck: bool):
        super().__init__()
        self.conv1, self.bn1 = _conv_bn(3, 64, 7, 2)
        self.maxpool = torch.nn.MaxPool2d(3, 2, 1)
        cin = 64
        for i, (n, planes) in enumerate(zip(blocks, (64, 128, 256, 512)), 1):
            layer = []
            for j in range(n):
                layer.append(_Block(cin, planes, 2 if j == 0 and i > 1 else 1, bottleneck))
                cin = planes * (4 if bottleneck else 1)
            setattr(self, f"layer{i}", torch.nn.Sequential(*layer))
        self.feature_dim = cin
        self.input_stage: torch.nn.Module | None = None  # build_architecture sets it

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.input_stage is not None:
            x = self.input_stage(x)
        x = self.maxpool(torch.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(torch.nn.functional.adaptive_avg_pool2d(x, 1), 1)


class _SmallCNN(torch.nn.Module):
    def __init__(self, width: int = 32, feature_dim: int = 128, grid: int = 1):
        super().__init__()
        chans = [3, width, width * 2, width * 4, feature_dim]
        layers: list[torch.nn.Module] = []
        for cin, cout in zip(chans[:-1], chans[1:]):
            layers += [*_conv_bn(cin, cout, 3, 2), torch.nn.ReLU()]
        self.features = torch.nn.Sequential(*layers)
        self.grid = grid
        self.feature_dim = feature_dim * grid * grid
        self.input_stage: torch.nn.Module | None = None  # build_architecture sets it

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.input_stage is not None:
            x = self.input_stage(x)
        return torch.flatten(torch.nn.functional.adaptive_avg_pool2d(self.features(x), self.grid), 1)


ARCHITECTURES = {"resnet18": lambda: _ResNet((2, 2, 2, 2), False),
                 "resnet34": lambda: _ResNet((3, 4, 6, 3), False),
                 "resnet50": lambda: _ResNet((3, 4, 6, 3), True), "small": _SmallCNN,
                 "small-spatial": lambda: _SmallCNN(grid=2)}


def fold_batchnorm(net: torch.nn.Module) -> torch.nn.Module:
    """Fold each eval-mode BatchNorm into the convolution before it (as the exporter's program
    did: the same function up to float rounding, a few % faster)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    conv, bn = torch.nn.Conv2d, torch.nn.BatchNorm2d
    for m in list(net.modules()):
        if isinstance(m, torch.nn.Sequential):
            for i in range(len(m) - 1):
                if isinstance(m[i], conv) and isinstance(m[i + 1], bn):
                    m[i], m[i + 1] = fuse_conv_bn_eval(m[i], m[i + 1]), torch.nn.Identity()
        for i in (1, 2, 3):
            c, b = getattr(m, f"conv{i}", None), getattr(m, f"bn{i}", None)
            if isinstance(c, conv) and isinstance(b, bn):
                setattr(m, f"conv{i}", fuse_conv_bn_eval(c, b))
                setattr(m, f"bn{i}", torch.nn.Identity())
    return net


_LUMA = (0.299, 0.587, 0.114)
INPUT_STAGES = ("rgb", "standardize", "gray")


class _InputStage(torch.nn.Module):
    """``holodex_cli.models.backbones.InputStage``: no weights, the same arithmetic."""

    def __init__(self, mode: str):
        super().__init__()
        self.mode = mode

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.mode == "gray":
            x = _LUMA[0] * x[:, 0:1] + _LUMA[1] * x[:, 1:2] + _LUMA[2] * x[:, 2:3]
        mean = x.mean(dim=(2, 3), keepdim=True)
        var = (x - mean).pow(2).mean(dim=(2, 3), keepdim=True)
        x = (x - mean) / torch.sqrt(var + 1e-4)
        return x.expand(-1, 3, -1, -1) if self.mode == "gray" else x


def build_architecture(arch: Any, path: Any = None, input_stage: Any = "rgb") -> torch.nn.Module:
    if arch not in ARCHITECTURES:
        raise BundleError(f"encoder architecture {arch!r} is not supported by this runtime "
                          f"(supported: {', '.join(ARCHITECTURES)}); update holodex", path=path)
    if input_stage not in INPUT_STAGES:
        raise BundleError(f"encoder input stage {input_stage!r} is not supported by this runtime "
                          f"(supported: {', '.join(INPUT_STAGES)}); update holodex", path=path)
    net = ARCHITECTURES[arch]()
    if input_stage != "rgb":  # a weightless child: the state-dict keys stay the backbone's
        net.input_stage = _InputStage(input_stage)
    return net


NORM_BUFFERS = ("feature_mean", "feature_std", "state_mean", "state_std", "action_mean",
                "action_std")


class BCHeadModule(torch.nn.Module):
    """``holodex_cli.models.bc.BCHead`` rebuilt in code (same state-dict keys and forward):
    ``(features (N, F), state (N, D))`` float32 -> action in joint units."""

    def __init__(self, input_dim: int, state_dim: int, hidden_dim: int, num_layers: int,
                 use_state: bool):
        super().__init__()
        mods: list[torch.nn.Module] = []
        d = input_dim + (state_dim if use_state else 0)
        for _ in range(num_layers):
            mods += [torch.nn.Linear(d, hidden_dim), torch.nn.ReLU()]
            d = hidden_dim
        mods.append(torch.nn.Linear(d, state_dim))
        self.head = torch.nn.Sequential(*mods)
        self.use_state = use_state
        for name in NORM_BUFFERS:
            self.register_buffer(name, torch.zeros(input_dim if name.startswith("feature")
                                                   else state_dim))

    def forward(self, features: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        x = (features - self.feature_mean) / self.feature_std
        if self.use_state:
            x = torch.cat([x, (state - self.state_mean) / self.state_std], dim=1)
        return self.head(x) * self.action_std + self.action_mean


def load_weights(module: torch.nn.Module, path, what: str, holder: str) -> torch.nn.Module:
    """Load bare tensors (``weights_only``, strict keys) from ``path`` into ``module``; anything
    else (pickled objects, wrong keys or shapes) is a BundleError naming ``what``, the tensors the
    file must hold (``holder``'s) and the file."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        module.load_state_dict(state, strict=True)
    except Exception as e:  # noqa: BLE001 - whatever went wrong, the file is unusable
        first = str(e).splitlines()[0][:200] if str(e) else ""
        raise BundleError(f"cannot load the {what} weights ({e.__class__.__name__}: {first}); the "
                          f"file must hold only the {holder}'s tensors; re-export", path=path) from None
    return module
