"""Thread counts for the native libraries that bring their own OpenMP.

The one thread setter of every stage that runs torch (training, index building, the offline
protocol, the ablation). The runtime must not import torch (a robot computer may not have it),
so it sets FAISS' pool with ``vinn_core.faiss_index.set_faiss_threads`` and, on its torch
backend only, torch's own count; that FAISS-only setter is the second one, and the only other.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

_cap: list[int] = []  # ``capped``: the most threads any stage may take in this process


def set_threads(n: int | None, *, processes: int | None = None) -> None:
    """FAISS and torch each bring OpenMP; give both an explicit thread count.

    ``n`` falsy: with ``processes`` given (the trainer's ranks on this machine) both get an equal
    share of the CPUs; without it torch keeps its count and FAISS gets the same one. Inside
    ``capped(m)`` no count exceeds ``m``, and a share is of ``m`` CPUs, not the machine's.
    """
    import faiss
    import torch

    cpus = _cap[-1] if _cap else (os.cpu_count() or 1)
    if not n and processes:
        n = max(1, cpus // int(processes))
    if _cap:
        n = min(int(n or cpus), cpus)
    if n:
        faiss.omp_set_num_threads(int(n))
        torch.set_num_threads(int(n))
    else:
        faiss.omp_set_num_threads(torch.get_num_threads())


@contextlib.contextmanager
def capped(n: int) -> Iterator[None]:
    """Every ``set_threads`` in this block gives at most ``n`` threads (a sweep job on its share
    of a node's CPUs), starting with ``n`` now; the counts before are restored after it."""
    import faiss
    import torch

    before = torch.get_num_threads(), faiss.omp_get_max_threads()
    _cap.append(max(1, int(n)))
    try:
        set_threads(n)
        yield
    finally:
        _cap.pop()
        torch.set_num_threads(before[0])
        faiss.omp_set_num_threads(before[1])
