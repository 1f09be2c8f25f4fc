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
# "auto": exact search up to this many frames, IVF above. Exact search costs ~0.07-0.1 ms per 1k
# 512-d frames on one core (p50 / p99 0.71 / 1.08 ms at 10k on an idle machine: over the 1 ms
# target), so from 5k frames IVF (nlist ~sqrt N, nprobe 16) takes over. Measured on one core
# under load ~5 (bench/bench_runtime.py, README), p50 / p99: at 10k 0.33 / 0.63 ms against
# flat's 0.70 / 1.24 ms; at 100k 1.26 / 1.86 ms. recall@1 against exact search, stored embeddings + noise of
# 0.3 their spread: 1.000 at 10k and 100k (0.6: 1.000 at 10k, 0.978 at 100k); held-out episodes
# of ResNet-18 features of the sim sample, the same probed fraction as at 10k: 0.999 (nprobe 8
# there: 0.990, hence 16). HNSW (M 32) reached recall@1 0.71 at 100k on random embeddings.
AUTO_FLAT_MAX = 5_000


def resolve_index_type(index_type: str, n: int) -> str:
    """``auto`` -> ``flat`` for at most ``AUTO_FLAT_MAX`` frames, else ``ivf``; others unchanged."""
    if index_type == "auto":
        return "flat" if n <= AUTO_FLAT_MAX else "ivf"
    return index_type


def set_faiss_threads(threads: int) -> None:
    """FAISS brings its own OpenMP pool; set it explicitly (the runtime uses 1)."""
    faiss.omp_set_num_threads(int(threads))


def auto_nlist(n: int) -> int:
    """IVF list count: about sqrt(N), but at least 39 training points per list (FAISS' rule)."""
    return max(1, min(int(round(math.sqrt(max(n, 1)))), n // 39))


def make_faiss_index(embeddings: np.ndarray, index_type: str = "flat", *, hnsw_m: int = 32,
                     hnsw_ef_construction: int = 40, hnsw_ef_search: int = 64,
                     ivf_nlist: int | None = None, ivf_nprobe: int = 16) -> faiss.Index:
    """Build and fill an index over (N, E) float32 embeddings; row i gets id i.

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
        index.nprobe = min(int(ivf_nprobe), nlist)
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
