import math

import pytest
import torch
from torch import nn

from holodex_cli.models.optim import LARS, build_optimizer, lr_at, param_groups


def test_lars_scales_weight_updates_by_the_trust_ratio_and_leaves_1d_params_plain():
    w = nn.Parameter(torch.tensor([[3.0, 4.0]]))  # ||w|| = 5
    b = nn.Parameter(torch.tensor([1.0, 1.0]))
    w.grad = torch.tensor([[0.6, 0.8]])  # ||g|| = 1
    b.grad = torch.tensor([0.5, -0.5])
    opt = LARS([{"params": [w], "weight_decay": 0.1}, {"params": [b], "weight_decay": 0.0}],
               lr=0.1, momentum=0.9, eta=0.01)
    opt.step()
    g = torch.tensor([[0.6, 0.8]]) + 0.1 * torch.tensor([[3.0, 4.0]])  # grad + wd * w
    trust = 0.01 * 5.0 / g.norm()
    assert torch.allclose(w.detach(), torch.tensor([[3.0, 4.0]]) - 0.1 * trust * g, atol=1e-7)
    assert torch.allclose(b.detach(), torch.tensor([1.0, 1.0]) - 0.1 * torch.tensor([0.5, -0.5]))
    # second step: momentum buffer = 0.9 * previous + new
    b.grad = torch.tensor([0.5, -0.5])
    opt.step()
    assert torch.allclose(b.detach(), torch.tensor([1.0, 1.0]) - 0.1 * (1 + 1.9) * torch.tensor([0.5, -0.5]))


def test_weight_decay_only_on_matrices_and_kernels():
    net = nn.Sequential(nn.Conv2d(3, 4, 3), nn.BatchNorm2d(4), nn.Flatten(), nn.Linear(4, 2))
    decay, no_decay = param_groups(net, 1e-4)
    assert [p.ndim for p in decay["params"]] == [4, 2] and decay["weight_decay"] == 1e-4
    assert all(p.ndim == 1 for p in no_decay["params"]) and no_decay["weight_decay"] == 0.0
    for name in ("adam", "sgd", "lars"):
        assert build_optimizer(name, net, 0.1, 1e-4).param_groups[0]["weight_decay"] == 1e-4


def test_lr_schedule_warmup_then_cosine_to_zero():
    assert lr_at(0, 100, 1.0, 10) == pytest.approx(0.1)
    assert lr_at(9, 100, 1.0, 10) == pytest.approx(1.0)
    assert lr_at(10, 100, 1.0, 10) == pytest.approx(1.0)
    assert lr_at(55, 100, 1.0, 10) == pytest.approx(0.5 * (1 + math.cos(math.pi * 0.5)))
    assert lr_at(100, 100, 1.0, 10) == pytest.approx(0.0, abs=1e-12)
    assert lr_at(50, 100, 0.3, 0, "constant") == 0.3

