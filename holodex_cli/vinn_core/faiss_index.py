"""FAISS indices over frame embeddings: exact (flat) or approximate (HNSW, IVF) L2 search.

All three use the L2 metric and therefore return *squared* distances (``vinn.true_l2`` turns
them into the true ones VINN's softmax wants). Imports numpy and faiss only, so the runtime can
use it. Ids are row numbers in the index's tables.
"""

from __future__ import annotations

import math

import faiss
import numpy as np

INDEX_TYPES = ("flat", "hnsw", "ivf")
# "auto": exact search up to this many frames, IVF above. Exact search costs ~0.1 ms per 1k 512-d
# frames on one core (p50 / p99 1.06 / 1.45 ms at 10k on an idle machine: over the 1 ms target).
# IVF lists hold ~IVF_LIST_FRAMES frames and auto_nprobe of them are probed: the ablation in
# bench/bench_ivf.py (docs/benchmarks.md) against the previous rule (nlist ~sqrt N, nprobe 16),
# one core, VINN's own search: at 100k random embeddings recall@1 0.976 -> 0.998 at noise 0.6
# of their spread, and on trajectory-like embeddings (random walks) p50 6.8 -> 1.2 ms, since
# ~sqrt N lists over clustered data are uneven and the probed ones are the big ones.
# HNSW (M 32) reached recall@1 0.71 at 100k on random embeddings.
AUTO_FLAT_MAX = 5_000


def resolve_index_type(index_type: str, n: int) -> str:
    """``auto`` -> ``flat`` for at most ``AUTO_FLAT_MAX`` frames, else ``ivf``; others unchanged."""
    if index_type == "auto":
        return "flat" if n <= AUTO_FLAT_MAX else "ivf"
    return index_type


def set_faiss_threads(threads: int) -> None:
    """FAISS brings its own OpenMP pool; set it explicitly (the runtime uses 1)."""
    faiss.omp_set_num_threads(int(threads))


IVF_LIST_FRAMES = 50  # frames per IVF list in the auto rule (FAISS wants >= 39 to train one)


def auto_nlist(n: int) -> int:
    """IVF list count: one list per ``IVF_LIST_FRAMES`` frames."""
    return max(1, int(n) // IVF_LIST_FRAMES)


def auto_nprobe(nlist: int) -> int:
    """IVF lists probed per query: 32, and 0.55 sqrt(nlist) from 3386 lists (169k frames) on.

    32 of 10k frames' 200 lists is the 16% that the previous rule probed there (its recall on
    real ResNet-18 features: README); at 100k random embeddings 32 of 2000 gave recall@1 0.998
    at noise 0.6, and 0.55 sqrt(nlist) keeps the probes growing with the lists beyond.
    """
    return max(1, min(int(nlist), max(32, math.ceil(0.55 * math.sqrt(max(int(nlist), 1))))))


def make_faiss_index(embeddings: np.ndarray, index_type: str = "flat", *, hnsw_m: int = 32,
                     hnsw_ef_construction: int = 40, hnsw_ef_search: int = 64,
                     ivf_nlist: int | None = None, ivf_nprobe: int | None = None) -> faiss.Index:
    """Build and fill an index over (N, E) float32 embeddings; row i gets id i. IVF's list and
    probe counts default to ``auto_nlist`` / ``auto_nprobe``.

    IVF indices get a direct map so that stored vectors can be read back (``reconstruct``),
    which the self-retrieval check uses.
    """
    x = np.ascontiguousarray(embeddings, dtype=np.float32)
    if x.ndim != 2 or x.shape[1] == 0:
        raise ValueError(f"embeddings must be (N, E) with E > 0, got shape {x.shape}")
    n, dim = x.shape
    if index_type == "flat":
        index = faiss.IndexFlatL2(dim)
    elif index_type == "hnsw":
        index = faiss.IndexHNSWFlat(dim, int(hnsw_m), faiss.METRIC_L2)
        index.hnsw.efConstruction = int(hnsw_ef_construction)
        index.hnsw.efSearch = int(hnsw_ef_search)
    elif index_type == "ivf":
        nlist = int(ivf_nlist) if ivf_nlist else auto_nlist(n)
        if nlist > n:
            raise ValueError(f"IVF needs at least nlist={nlist} frames to train, got {n}")
        quantizer = faiss.IndexFlatL2(dim)
        index = faiss.IndexIVFFlat(quantizer, dim, nlist, faiss.METRIC_L2)
        index.cp.seed = 1234  # k-means seed: the same embeddings give the same lists
        index.train(x)
        index.nprobe = auto_nprobe(nlist) if ivf_nprobe is None else min(int(ivf_nprobe), nlist)
    else:
        raise ValueError(f"unknown index type {index_type!r}; choose one of {', '.join(INDEX_TYPES)}")
    index.add(x)
    if index_type == "ivf":
        index.make_direct_map()
    return index


def index_type_of(index: faiss.Index) -> str:
    if isinstance(index, faiss.IndexHNSW):
        return "hnsw"
    if faiss.try_extract_index_ivf(index) is not None:
        return "ivf"
    return "flat"


def set_search_params(index: faiss.Index, *, ef_search: int | None = None,
                      nprobe: int | None = None) -> None:
    """Recall/speed knobs of the approximate indices (ignored for the ones they do not apply to)."""
    if ef_search is not None and isinstance(index, faiss.IndexHNSW):
        index.hnsw.efSearch = int(ef_search)
    ivf = faiss.try_extract_index_ivf(index)
    if nprobe is not None and ivf is not None:
        ivf.nprobe = min(int(nprobe), ivf.nlist)


def search_params(index: faiss.Index) -> dict[str, int]:
    if isinstance(index, faiss.IndexHNSW):
        return {"ef_search": int(index.hnsw.efSearch), "m": int(index.hnsw.nb_neighbors(1))}
    ivf = faiss.try_extract_index_ivf(index)
    if ivf is not None:
        return {"nprobe": int(ivf.nprobe), "nlist": int(ivf.nlist)}
    return {}


def write_index(index: faiss.Index, path) -> None:
    faiss.write_index(index, str(path))


def read_index(path) -> faiss.Index:
    return faiss.read_index(str(path))


def reconstruct(index: faiss.Index, row: int) -> np.ndarray:
    """The stored embedding of one row (flat, HNSW-flat and direct-mapped IVF-flat are exact)."""
    return index.reconstruct(int(row))
