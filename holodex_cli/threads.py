"""Thread counts for the native libraries that bring their own OpenMP."""

from __future__ import annotations


def set_threads(n: int | None) -> None:
    """FAISS and torch each bring OpenMP; give both an explicit thread count."""
    import faiss
    import torch

    if n:
        faiss.omp_set_num_threads(int(n))
        torch.set_num_threads(int(n))
    else:
        faiss.omp_set_num_threads(torch.get_num_threads())
