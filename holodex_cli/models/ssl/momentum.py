"""Momentum (EMA) target networks, shared by BYOL and MoCo v3.

The target is a frozen copy of the online network. After every optimiser step its parameters
move towards the online ones, ``target = tau * target + (1 - tau) * online``, with ``tau``
rising from ``tau_base`` to 1 on a cosine schedule (BYOL eq. and MoCo v3's momentum schedule,
``tau = 1 - (1 - tau_base) * (cos(pi k / K) + 1) / 2``). Only parameters are averaged; buffers
(BatchNorm running statistics) are copied, so the target evaluates like the online network.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn


def cosine_tau(step: int, total_steps: int, tau_base: float) -> float:
    """EMA coefficient after optimiser step ``step`` (0-based) of ``total_steps``."""
    if total_steps <= 0:
        return float(tau_base)
    k = min(max(step, 0), total_steps)
    return 1.0 - (1.0 - tau_base) * (math.cos(math.pi * k / total_steps) + 1.0) / 2.0


def make_target(online: nn.Module) -> nn.Module:
    """A frozen deep copy of ``online`` (no gradients; stays in train mode like the online net)."""
    target = copy.deepcopy(online)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


@torch.no_grad()
def ema_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """``target.p = tau * target.p + (1 - tau) * online.p`` for parameters; buffers copied."""
    t_params = [p for p in target.parameters()]
    o_params = [p.detach() for p in online.parameters()]
    if len(t_params) != len(o_params):
        raise ValueError("target and online networks differ in structure")
    if t_params:
        torch._foreach_lerp_(t_params, o_params, 1.0 - float(tau))
    for tb, ob in zip(target.buffers(), online.buffers()):
        tb.copy_(ob)
