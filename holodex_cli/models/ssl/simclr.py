"""SimCLR (Chen et al., 2020): NT-Xent over L2-normalised projections of two views.

Projector ``feature_dim -> feature_dim -> 128`` (BN+ReLU hidden layer). Temperature 0.2: the
paper's 0.1 is tuned for 4096-image batches, and smaller batches (robot datasets train with
64-256) favour a higher value; 0.5 is its CIFAR setting. Under DDP the negatives are the whole
global batch (gathered with gradient).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from holodex_cli.models import distributed
from holodex_cli.models.ssl.base import Projected, SSLMethod, feature_dim
from holodex_cli.models.mlp import mlp


def nt_xent_loss(z1: torch.Tensor, z2: torch.Tensor, temperature: float = 0.2) -> torch.Tensor:
    """Mean NT-Xent over the 2N local anchors; candidates are all 2N (x ranks) embeddings.

    Row ``i`` of ``z1`` and ``z2`` are the two views of one image. With every embedding equal
    the loss is ``ln(2N - 1)`` (N = global batch), the collapse value.
    """
    z1 = F.normalize(z1.float(), dim=-1)
    z2 = F.normalize(z2.float(), dim=-1)
    n = z1.shape[0]
    g1 = distributed.gather(z1)
    g2 = distributed.gather(z2)
    big_n = g1.shape[0]
    offset = distributed.rank() * n
    anchors = torch.cat([z1, z2], dim=0)  # (2n, d)
    candidates = torch.cat([g1, g2], dim=0)  # (2N, d)
    logits = anchors @ candidates.T / temperature
    local = torch.arange(n, device=z1.device) + offset
    self_idx = torch.cat([local, local + big_n])
    pos_idx = torch.cat([local + big_n, local])
    is_self = torch.zeros_like(logits, dtype=torch.bool)
    is_self[torch.arange(2 * n, device=z1.device), self_idx] = True
    return F.cross_entropy(logits.masked_fill(is_self, float("-inf")), pos_idx)


class SimCLR(SSLMethod):
    name = "simclr"

    def __init__(self, backbone: nn.Module, proj_hidden_dim: int | None = None,
                 proj_dim: int = 128, temperature: float = 0.2):
        super().__init__()
        dim = feature_dim(backbone)
        hidden = int(proj_hidden_dim or dim)
        self.online = Projected(backbone, mlp([dim, hidden, proj_dim]))
        self.temperature = float(temperature)
        self._record(proj_hidden_dim=hidden, proj_dim=proj_dim, temperature=temperature)

    @property
    def backbone(self) -> nn.Module:
        return self.online.backbone

    def forward(self, view1: torch.Tensor, view2: torch.Tensor) -> torch.Tensor:
        return nt_xent_loss(self.online(view1), self.online(view2), self.temperature)
