"""Thread counts for the native libraries that bring their own OpenMP.

The one thread setter of every stage that runs torch (training, index building, the offline
protocol, the ablation). The runtime must not import torch (a robot computer may not have it),
so it sets FAISS' pool with ``vinn_core.faiss_index.set_faiss_threads`` and, on its torch
backend only, torch's own count; that FAISS-only setter is the second one, and the only other.
"""

from __future__ import annotations

import os


def set_threads(n: int | None, *, processes: int | None = None) -> None:
    """FAISS and torch each bring OpenMP; give both an explicit thread count.

    ``n`` falsy: with ``processes`` given (the trainer's ranks on this machine) both get an equal
    share of the CPUs; without it torch keeps its count and FAISS gets the same one.
    """
    import faiss
    import torch

    if not n and processes:
        n = max(1, (os.cpu_count() or 1) // int(processes))
    if n:
        faiss.omp_set_num_threads(int(n))
        torch.set_num_threads(int(n))
    else:
        faiss.omp_set_num_threads(torch.get_num_threads())
