"""MoCo v3 for ResNets (Chen, Xie, He, 2021): a predictor against a momentum encoder's keys.

Projector ``feature_dim -> 4096 -> 256`` ending in a BatchNorm without affine parameters,
predictor ``256 -> 4096 -> 256``, no biases; loss ``InfoNCE(q1, k2) + InfoNCE(q2, k1)``, each
scaled by ``2T`` with T = 1.0 (0.2 is the ViT setting); momentum 0.99 -> 1 on a cosine
schedule. The momentum update runs after each optimiser step (the reference code runs it
before the next forward, which is the same sequence of weights). Under DDP the keys of the
whole global batch are the negatives.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from holodex_cli.models import distributed
from holodex_cli.models.ssl.base import Projected, SSLMethod, feature_dim
from holodex_cli.models.mlp import mlp
from holodex_cli.models.ssl.momentum import cosine_tau, ema_update, make_target


def infonce_loss(q: torch.Tensor, k: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
    """``2T * CE(q k^T / T)``: query i's positive is key i; keys of all ranks are negatives."""
    q = F.normalize(q.float(), dim=-1)
    k = F.normalize(k.detach().float(), dim=-1)
    keys = distributed.gather(k, with_grad=False)
    logits = q @ keys.T / temperature
    labels = torch.arange(q.shape[0], device=q.device) + distributed.rank() * q.shape[0]
    return F.cross_entropy(logits, labels) * (2.0 * temperature)


class MoCoV3(SSLMethod):
    name = "mocov3"

    def __init__(self, backbone: nn.Module, proj_hidden_dim: int = 4096, proj_dim: int = 256,
                 pred_hidden_dim: int = 4096, temperature: float = 1.0,
                 momentum_base: float = 0.99):
        super().__init__()
        dim = feature_dim(backbone)
        projector = mlp([dim, proj_hidden_dim, proj_dim], bias=False, last_bn=True,
                        last_bn_affine=False)
        self.online = Projected(backbone, projector)
        self.predictor = mlp([proj_dim, pred_hidden_dim, proj_dim], bias=False)
        self.target = make_target(self.online)
        self.temperature = float(temperature)
        self.momentum_base = float(momentum_base)
        self.momentum = float(momentum_base)
        self._record(proj_hidden_dim=proj_hidden_dim, proj_dim=proj_dim,
                     pred_hidden_dim=pred_hidden_dim, temperature=temperature,
                     momentum_base=momentum_base)

    @property
    def backbone(self) -> nn.Module:
        return self.online.backbone

    def forward(self, view1: torch.Tensor, view2: torch.Tensor) -> torch.Tensor:
        q1 = self.predictor(self.online(view1))
        q2 = self.predictor(self.online(view2))
        with torch.no_grad():
            k1 = self.target(view1)
            k2 = self.target(view2)
        return (infonce_loss(q1, k2, self.temperature) + infonce_loss(q2, k1, self.temperature))

    def on_step_end(self, step: int, total_steps: int) -> None:
        self.momentum = cosine_tau(step, total_steps, self.momentum_base)
        ema_update(self.target, self.online, self.momentum)
