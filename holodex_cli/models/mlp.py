"""The one MLP builder: the SSL methods' projection / prediction heads and BC's action head.

Hidden layers are Linear -> BatchNorm1d -> ReLU (SSL heads) or Linear -> ReLU (``batch_norm=False``,
BC's head); the output layer is a plain Linear, optionally followed by a BatchNorm (MoCo v3's
projector ends in a BN without affine parameters).
"""

from __future__ import annotations

from typing import Sequence

from torch import nn


def mlp(dims: Sequence[int], *, batch_norm: bool = True, bias: bool = True, last_bn: bool = False,
        last_bn_affine: bool = True) -> nn.Sequential:
    """``dims = [in, hidden..., out]`` -> an MLP with (BN +) ReLU after every hidden layer."""
    dims = [int(d) for d in dims]
    if len(dims) < 2 or any(d <= 0 for d in dims):
        raise ValueError(f"mlp needs at least [in, out] positive widths, got {dims}")
    layers: list[nn.Module] = []
    for i, (cin, cout) in enumerate(zip(dims[:-1], dims[1:])):
        last = i == len(dims) - 2
        # the output Linear before a BN needs no bias (BN's shift replaces it)
        layers.append(nn.Linear(cin, cout, bias=bias and (not last or not last_bn)))
        if not last:
            layers += ([nn.BatchNorm1d(cout)] if batch_norm else []) + [nn.ReLU(inplace=True)]
        elif last_bn:
            layers.append(nn.BatchNorm1d(cout, affine=last_bn_affine))
    return nn.Sequential(*layers)
