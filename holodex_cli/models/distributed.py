"""Distributed data-parallel plumbing: process group from torchrun's environment, gathers.

``torchrun --nproc-per-node N -m holodex_cli train-encoder ...`` sets RANK / WORLD_SIZE /
LOCAL_RANK / MASTER_ADDR / MASTER_PORT; :func:`init_from_env` joins that group with gloo on CPU
and NCCL on CUDA. Methods that need the whole global batch (SimCLR / MoCo negatives, VICReg
statistics) use :func:`gather` -- an all_gather whose backward sums the gradients of every
rank's loss and returns this rank's slice, so that with DDP's gradient averaging the update
equals that of one process with the global batch (up to per-rank BatchNorm statistics).
"""

from __future__ import annotations

import datetime
import logging
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

log = logging.getLogger(__name__)


@dataclass
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    owns_group: bool = False  # True when init_from_env created the group (and must destroy it)

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def close(self) -> None:
        if self.owns_group and dist.is_initialized():
            dist.destroy_process_group()
            self.owns_group = False


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def init_from_env(device_type: str) -> DistContext:
    """Join the process group described by torchrun's environment (or a single process)."""
    if dist.is_available() and dist.is_initialized():
        return DistContext(dist.get_rank(), dist.get_world_size(),
                           int(os.environ.get("LOCAL_RANK", dist.get_rank())), owns_group=False)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1 or not dist.is_available():
        return DistContext()
    backend = "nccl" if device_type == "cuda" else "gloo"
    dist.init_process_group(backend=backend, timeout=datetime.timedelta(minutes=30))
    ctx = DistContext(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", 0)),
                      owns_group=True)
    log.info("distributed: rank %d of %d (%s)", ctx.rank, ctx.world_size, backend)
    return ctx


class _GatherWithGrad(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor) -> tuple[torch.Tensor, ...]:  # type: ignore[override]
        out = [torch.empty_like(x) for _ in range(dist.get_world_size())]
        dist.all_gather(out, x.contiguous())
        return tuple(out)

    @staticmethod
    def backward(ctx, *grads: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        g = torch.stack([gr.contiguous() for gr in grads])
        dist.all_reduce(g, op=dist.ReduceOp.SUM)
        return g[dist.get_rank()]


def gather(x: torch.Tensor, *, with_grad: bool = True) -> torch.Tensor:
    """Concatenate ``x`` (same shape on every rank) along dim 0 over all ranks, rank order."""
    if not is_distributed():
        return x
    if with_grad and x.requires_grad:
        return torch.cat(_GatherWithGrad.apply(x), dim=0)
    out = [torch.empty_like(x) for _ in range(dist.get_world_size())]
    dist.all_gather(out, x.detach().contiguous())
    return torch.cat(out, dim=0)


def rank() -> int:
    return dist.get_rank() if is_distributed() else 0


def all_reduce_mean(x: torch.Tensor) -> torch.Tensor:
    """Mean of a tensor over ranks (a copy; ``x`` itself is unchanged)."""
    if not is_distributed():
        return x.clone()
    y = x.detach().clone()
    dist.all_reduce(y, op=dist.ReduceOp.SUM)
    return y / dist.get_world_size()


@torch.no_grad()
def average_buffers(module: torch.nn.Module) -> None:
    """Average floating buffers (BatchNorm running statistics) over ranks; others from rank 0.

    DDP re-broadcasts rank 0's buffers before each forward, so after the last step every rank
    holds the statistics of its own last batches; averaging gives all ranks one model.
    """
    if not is_distributed():
        return
    for b in module.buffers():
        if b.is_floating_point():
            dist.all_reduce(b, op=dist.ReduceOp.SUM)
            b.div_(dist.get_world_size())
        else:
            dist.broadcast(b, src=0)


def barrier() -> None:
    if is_distributed():
        dist.barrier()

