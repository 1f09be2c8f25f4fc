"""BYOL (Grill et al., 2020): predict an EMA target's projection of the other view.

Projector 512->4096->256 and predictor 256->4096->256 (BN+ReLU hidden layers), symmetric loss
``2 - 2 cos(p, z')`` summed over both view orders, target = EMA of the online backbone+projector
with the cosine schedule of ``momentum.cosine_tau`` (``tau_base`` 0.99 suits 100-300 epochs;
0.97 ~40 epochs, 0.996 ~1000).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from holodex_cli.models.ssl.base import Projected, SSLMethod, feature_dim
from holodex_cli.models.mlp import mlp
from holodex_cli.models.ssl.momentum import cosine_tau, ema_update, make_target


def byol_loss(p: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of ``2 - 2 cos(p_i, z_i)`` (``z`` is treated as a constant)."""
    return (2.0 - 2.0 * F.cosine_similarity(p.float(), z.detach().float(), dim=-1)).mean()


class BYOL(SSLMethod):
    name = "byol"

    def __init__(self, backbone: nn.Module, proj_hidden_dim: int = 4096, proj_dim: int = 256,
                 pred_hidden_dim: int = 4096, tau_base: float = 0.99):
        super().__init__()
        dim = feature_dim(backbone)
        self.online = Projected(backbone, mlp([dim, proj_hidden_dim, proj_dim]))
        self.predictor = mlp([proj_dim, pred_hidden_dim, proj_dim])
        self.target = make_target(self.online)
        self.tau_base = float(tau_base)
        self.tau = float(tau_base)
        self._record(proj_hidden_dim=proj_hidden_dim, proj_dim=proj_dim,
                     pred_hidden_dim=pred_hidden_dim, tau_base=tau_base)

    @property
    def backbone(self) -> nn.Module:
        return self.online.backbone

    def forward(self, view1: torch.Tensor, view2: torch.Tensor) -> torch.Tensor:
        p1 = self.predictor(self.online(view1))
        p2 = self.predictor(self.online(view2))
        with torch.no_grad():
            t1 = self.target(view1)
            t2 = self.target(view2)
        return byol_loss(p1, t2) + byol_loss(p2, t1)

    def on_step_end(self, step: int, total_steps: int) -> None:
        self.tau = cosine_tau(step, total_steps, self.tau_base)
        ema_update(self.target, self.online, self.tau)
