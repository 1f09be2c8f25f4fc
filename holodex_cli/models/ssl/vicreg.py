"""VICReg (Bardes et al., 2022): invariance + variance + covariance on an expander's output.

Expander ``feature_dim -> 8192 -> 8192 -> 8192`` (BN+ReLU hidden layers, bias-free last
layer); loss ``25 * MSE + 25 * variance + 1 * covariance``. Variance: hinge at 1 on each
dimension's std (``sqrt(var + 1e-4)``), averaged over dimensions and over the two branches.
Covariance: squared off-diagonal entries of the centred features' covariance, divided by the
dimension, summed over the branches. Under DDP the statistics use the whole global batch.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from holodex_cli.models import distributed
from holodex_cli.models.ssl.base import Projected, SSLMethod, feature_dim
from holodex_cli.models.mlp import mlp


def variance_loss(x: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    std = torch.sqrt(x.var(dim=0) + eps)
    return F.relu(1.0 - std).mean()


def covariance_loss(x: torch.Tensor) -> torch.Tensor:
    n, d = x.shape
    x = x - x.mean(dim=0)
    cov = (x.T @ x) / (n - 1)
    off = cov - torch.diag(torch.diagonal(cov))
    return off.pow(2).sum() / d


def vicreg_loss(x: torch.Tensor, y: torch.Tensor, sim_coeff: float = 25.0,
                std_coeff: float = 25.0, cov_coeff: float = 1.0) -> torch.Tensor:
    x, y = x.float(), y.float()
    invariance = F.mse_loss(x, y)
    gx, gy = distributed.gather(x), distributed.gather(y)
    variance = (variance_loss(gx) + variance_loss(gy)) / 2.0
    covariance = covariance_loss(gx) + covariance_loss(gy)
    return sim_coeff * invariance + std_coeff * variance + cov_coeff * covariance


class VICReg(SSLMethod):
    name = "vicreg"

    @classmethod
    def head_width_options(cls) -> list[str]:
        return super().head_width_options() + ["proj_dim"]  # the expander's output is as wide

    def __init__(self, backbone: nn.Module, proj_hidden_dim: int = 8192, proj_dim: int = 8192,
                 sim_coeff: float = 25.0, std_coeff: float = 25.0, cov_coeff: float = 1.0):
        super().__init__()
        dim = feature_dim(backbone)
        expander = mlp([dim, proj_hidden_dim, proj_hidden_dim, proj_dim])
        expander[-1] = nn.Linear(proj_hidden_dim, proj_dim, bias=False)
        self.online = Projected(backbone, expander)
        self.coeffs = (float(sim_coeff), float(std_coeff), float(cov_coeff))
        self._record(proj_hidden_dim=proj_hidden_dim, proj_dim=proj_dim, sim_coeff=sim_coeff,
                     std_coeff=std_coeff, cov_coeff=cov_coeff)

    @property
    def backbone(self) -> nn.Module:
        return self.online.backbone

    def forward(self, view1: torch.Tensor, view2: torch.Tensor) -> torch.Tensor:
        return vicreg_loss(self.online(view1), self.online(view2), *self.coeffs)
