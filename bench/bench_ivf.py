"""IVF list count and probe count against search time and recall@1 (the ablation behind
``--index auto``'s IVF defaults; prints figures, no assertions).

    OMP_NUM_THREADS=1 taskset -c 1 python bench/bench_ivf.py [--sizes 10000,30000,100000]
        [--nlist sqrt,auto,N/50] [--nprobe 8,16,24,32] [--calls 1000] [--data random,walks]

For each database size and each (nlist, nprobe): one IVF index over the same 512-d float32
embeddings, timed through VINN's own search (``NeighbourSearch`` with the default options, which
fetch 164 candidates for the recency buffer and the min-step filter) one query at a time on one
thread, and recall@1 against
exact search on 1000 stored embeddings plus N(0, σ²) noise per dimension, σ = 0.3 and 0.6 of the
embeddings' spread (a live frame near a demo frame, and a farther one). ``--nlist`` takes
``sqrt`` (√N, the rule before this ablation), ``auto`` (``auto_nlist``, today's rule), or
``N/<size>`` (lists of about that many frames). Data: ``random`` (i.i.d. Gaussian, no structure:
the hard case for IVF) and ``walks`` (demos as random walks, 100 frames each: frames of one demo
sit close together, as a trajectory's do). Shared cores make the times noisy: quote idle runs.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from holodex_cli.vinn_core.faiss_index import (auto_nlist, auto_nprobe, make_faiss_index,  # noqa: E402
                                               set_faiss_threads)
from holodex_cli.vinn_core.retrieval import NeighbourSearch, VinnOptions, next_rows  # noqa: E402

DIM, STATE_DIM, WALK = 512, 16, 100


def embeddings(kind: str, n: int, rng) -> np.ndarray:
    if kind == "random":
        return rng.standard_normal((n, DIM)).astype(np.float32)
    if kind == "walks":  # each demo starts anywhere and moves by small steps
        starts = rng.standard_normal((math.ceil(n / WALK), 1, DIM))
        steps = 0.15 * rng.standard_normal((len(starts), WALK, DIM))
        return (starts + np.cumsum(steps, axis=1)).reshape(-1, DIM)[:n].astype(np.float32)
    raise SystemExit(f"unknown --data {kind!r}; choose random or walks")


def nlist_for(rule: str, n: int) -> int:
    if rule == "sqrt":
        return max(1, min(round(math.sqrt(n)), n // 39))
    if rule == "auto":
        return auto_nlist(n)
    if rule.startswith("N/"):
        return max(1, min(n // int(rule[2:]), n // 39))
    raise SystemExit(f"unknown --nlist rule {rule!r}; choose sqrt, auto or N/<frames per list>")


def recall_at_1(index, truth: np.ndarray, queries: np.ndarray) -> float:
    return float(np.mean(index.search(queries, 1)[1][:, 0] == truth))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="10000,30000,100000")
    ap.add_argument("--nlist", default="sqrt,auto")
    ap.add_argument("--nprobe", default="8,16,24,32", help="probe counts; 'auto' for auto_nprobe")
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--data", default="random,walks")
    args = ap.parse_args()
    set_faiss_threads(1)
    opts = VinnOptions()
    print(f"IVF search, 1 thread, {DIM}-d, {opts.fetch_count()} fetched; load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores")
    for kind in args.data.split(","):
        for n in (int(s) for s in args.sizes.split(",")):
            rng = np.random.default_rng(0)
            emb = embeddings(kind, n, rng)
            flat = make_faiss_index(emb, "flat")
            spread = float(emb.std())
            pick = rng.integers(0, n, 1000)
            noisy = {s: emb[pick] + s * spread * rng.standard_normal((1000, DIM)).astype(np.float32)
                     for s in (0.3, 0.6)}
            truth = {s: flat.search(q, 1)[1][:, 0] for s, q in noisy.items()}
            states = rng.standard_normal((n, STATE_DIM)).astype(np.float32)
            episode = np.arange(n) // WALK
            tables = dict(episode=episode, next_row=next_rows(episode, 1))
            seen = set()
            for rule in args.nlist.split(","):
                nlist = nlist_for(rule, n)
                for probe in args.nprobe.split(","):
                    nprobe = auto_nprobe(nlist) if probe == "auto" else min(int(probe), nlist)
                    if (nlist, nprobe) in seen:
                        continue
                    seen.add((nlist, nprobe))
                    t = time.perf_counter()
                    ivf = make_faiss_index(emb, "ivf", ivf_nlist=nlist, ivf_nprobe=nprobe)
                    built = time.perf_counter() - t
                    search = NeighbourSearch(ivf, states, opts, **tables)
                    q = noisy[0.3]
                    for i in range(20):
                        search.search(q[i], states[0])
                    times = []
                    for i in range(args.calls):
                        t = time.perf_counter()
                        search.search(q[i % 1000], states[0])
                        times.append(time.perf_counter() - t)
                    ms = np.asarray(times) * 1e3
                    rec = "  ".join(f"{recall_at_1(ivf, truth[s], qs):.3f}" for s, qs in noisy.items())
                    print(f"  {kind:<6} N={n:>6}  {rule:<5} nlist {nlist:>5}  nprobe {nprobe:>3}  "
                          f"p50 {np.percentile(ms, 50):5.2f} ms  p99 {np.percentile(ms, 99):5.2f} ms  "
                          f"recall@1 (noise 0.3, 0.6) {rec}  built {built:5.1f} s", flush=True)
            print(f"  (load average {os.getloadavg()[0]:.2f})", flush=True)


if __name__ == "__main__":
    main()
