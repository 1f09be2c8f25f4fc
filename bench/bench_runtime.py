"""Runtime latency, footprint and index-building throughput (prints figures; no assertions).

    OMP_NUM_THREADS=1 taskset -c 1 python bench/bench_runtime.py [--calls 1000]
        [--sizes 1000,10000,100000] [--backends onnx,torch] [--no-int8] [--no-fresh]
        [--no-serve] [--skip-build]

Per-action latency on 1 thread with a random-init ResNet-18 at 128 px and indices of random
512-d embeddings (the first ``INT8_ROWS`` rows: the encoder's embeddings of synthetic frames,
which the int8 export check searches), per runtime backend, against the original Holo-Dex
deployment approach measured in the same run (eager torchvision model, torch distances to every
embedding, then a full sort). The bundle's index is what ``build-index --index auto`` picks for
the size (flat up to ``AUTO_FLAT_MAX`` frames, IVF above); exact flat search is timed beside it
with recall@1 of the auto index against flat on stored embeddings plus noise. "onnx" is
``Policy.load(backend="onnx")``: the bundle's ONNX encoder in ONNX Runtime, numpy
preprocessing, no torch; "onnx int8" the same with ``precision="int8"`` (the bundle exported
with an int8 encoder, ``write_vinn_bundle(int8=...)``); "torch" rebuilds the encoder in code from
the bundle's bare weights (BatchNorm folded, the memory format the bundle records). At the first
size: where an ONNX ``act`` spends its time (crop + resize, normalisation, ONNX Runtime float and
int8, search + VINN), the other torch memory format and stored-size input (no crop/resize). Also
IVF and HNSW indices from ``--ivf-from`` frames (search time and recall@1 against flat), time to
first action and peak RSS of a fresh process per backend (``Policy.load`` + first ``act``,
imports included), the loopback round trip that ``holodex serve`` adds, and index building
(frames embedded per second).
Figures on shared cores are noisy: run it on an idle machine for numbers to quote.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from holodex_cli.imageops import crop_resize, to_model_input  # noqa: E402
from holodex_cli.bundle.vinn import Int8Request, write_vinn_bundle  # noqa: E402
from holodex_cli.vinn_core.faiss_index import (AUTO_FLAT_MAX, index_type_of, make_faiss_index,  # noqa: E402
                                               resolve_index_type, search_params)
from holodex_cli.vinn_core.retrieval import VinnOptions, next_rows  # noqa: E402
from holodex_cli.models.backbones import build_backbone  # noqa: E402
from holodex_cli.models.encoder_store import EncoderSpec  # noqa: E402
from holodex_cli.runtime import Policy  # noqa: E402
from holodex_cli.threads import set_threads  # noqa: E402

RAW = (240, 320)
CROP = (40, 0, 240, 240)
STORED = (128, 128)
DIM = 512
STATE_DIM = 16
INT8_ROWS = 256  # index rows that are real embeddings (of synthetic frames), for the int8 check


def percentiles(times: list[float]) -> str:
    a = np.asarray(times) * 1e3
    return (f"p50 {np.percentile(a, 50):7.2f} ms  p99 {np.percentile(a, 99):7.2f} ms  "
            f"mean {a.mean():7.2f} ms  ({len(a)} calls)")


def row(n: int, what: str, label: str, times: list[float], extra: str = "") -> None:
    print(f"  N={n:>6}  {what:<6}  {label:<44} {percentiles(times)}{extra}")


def timed(fn, calls: int, warmup: int = 20) -> list[float]:
    for i in range(warmup):
        fn(i)
    out = []
    for i in range(calls):
        t = time.perf_counter()
        fn(i)
        out.append(time.perf_counter() - t)
    return out


def synthetic_frames(rng, count: int) -> np.ndarray:
    """Smooth random colour fields at the stored size: unlike pixel noise, their embeddings
    differ, so nearest-neighbour agreement means something."""
    low = rng.integers(0, 256, (count, 8, 8, 3), dtype=np.uint8)
    return crop_resize(low, None, STORED)


def make_bundle(root: Path, n: int, backbone, spec, rng, int8: bool) -> Path:
    frames = synthetic_frames(rng, min(INT8_ROWS, n))
    x = to_model_input(torch.from_numpy(frames), spec.image_size, spec.mean, spec.std)
    with torch.no_grad():
        real = backbone(x).numpy()
    emb = rng.standard_normal((n, DIM)).astype(np.float32) * float(np.linalg.norm(real, axis=1).mean()
                                                                   / np.sqrt(DIM))
    emb[:len(real)] = real
    episode = (np.arange(n) // 100).astype(np.int32)
    tables = {"state": rng.standard_normal((n, STATE_DIM)).astype(np.float32),
              "next_row": next_rows(episode, 1), "episode": episode,
              "frame": (np.arange(n) % 100).astype(np.int64), "dataset_row": np.arange(n, dtype=np.int64),
              "timestamp": np.arange(n, dtype=np.int64) * 200_000_000}
    pre = {"cam_1": {"source_height": RAW[0], "source_width": RAW[1], "crop": list(CROP),
                     "height": STORED[0], "width": STORED[1]}}
    out = root / f"bundle_{n}"
    request = Int8Request(frames=x.numpy(), rows=np.arange(len(real))) if int8 else None
    write_vinn_bundle(out, backbone=backbone, spec=spec, cameras=["cam_1"], camera_preprocess=pre,
                      faiss_index=make_faiss_index(emb, resolve_index_type("auto", n)), tables=tables,
                      options=VinnOptions(k=5, k_ahead=1), joint_names=[f"j{i}" for i in range(STATE_DIM)],
                      rate_hz=5.0, check_inputs=x[:8], int8=request)
    return out


def recall_at_1(index, flat, emb: np.ndarray, rng, sigma: float, count: int = 1000) -> float:
    """recall@1 of ``index`` against exact ``flat`` on stored embeddings plus N(0, sigma^2) noise
    per dimension, in units of the embeddings' per-dimension spread."""
    pick = rng.integers(0, len(emb), count)
    spread = float(emb.std())
    q = emb[pick] + sigma * spread * rng.standard_normal((count, emb.shape[1])).astype(np.float32)
    return float(np.mean(index.search(q, 1)[1][:, 0] == flat.search(q, 1)[1][:, 0]))


def interleaved(fns: dict, calls: int, warmup: int = 20, block: int = 1) -> dict[str, list[float]]:
    """Time several variants in turn, ``block`` calls each (after one untimed call), so that
    load hits them alike. Searches use blocks: call by call, one index's scan would evict the
    other's from the caches, which a loop of searches alone does not see."""
    for i in range(warmup):
        for fn in fns.values():
            fn(i)
    out: dict[str, list[float]] = {k: [] for k in fns}
    for start in range(0, calls, block):
        for k, fn in fns.items():
            if block > 1:
                fn(start)
            for i in range(start, min(start + block, calls)):
                t = time.perf_counter()
                fn(i)
                out[k].append(time.perf_counter() - t)
    return out


class OriginalApproach:
    """Holo-Dex's deployment loop: eager model, torch.norm to every embedding, full sort."""

    def __init__(self, backbone, spec, embeddings: np.ndarray, k: int = 5):
        self.model, self.spec, self.k = backbone, spec, k
        self.db = torch.from_numpy(embeddings)

    def search(self, q: torch.Tensor) -> torch.Tensor:
        d = torch.norm(self.db - q, dim=1)
        return torch.sort(d).indices[: self.k]

    def act(self, image: np.ndarray) -> torch.Tensor:
        frame = crop_resize(image[None], CROP, STORED)
        with torch.no_grad():
            x = to_model_input(torch.from_numpy(frame), self.spec.image_size, self.spec.mean, self.spec.std)
            q = self.model(x)[0]
        return self.search(q)


def bench_latency(args, root: Path) -> None:
    set_threads(1)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    backbone = build_backbone("resnet18").eval()
    spec = EncoderSpec(arch="resnet18", image_size=128, feature_dim=512, cameras=["cam_1"],
                       mean=[0.485, 0.456, 0.406], std=[0.229, 0.224, 0.225])
    images = rng.integers(0, 256, (8, *RAW, 3), dtype=np.uint8)
    print(f"latency, 1 thread, ResNet-18 @128 px, raw {RAW} -> crop {CROP} -> {STORED}, k=5; "
          f"--index auto: flat up to {AUTO_FLAT_MAX} frames, ivf above")
    for n in args.sizes:
        path = make_bundle(root, n, backbone, spec, rng, int8=args.int8 and "onnx" in args.backends)
        states = rng.standard_normal((64, STATE_DIM))
        queries = rng.standard_normal((64, DIM)).astype(np.float32)
        policies = {b: Policy.load(path, threads=1, backend=b) for b in args.backends}
        if args.int8 and "onnx" in policies:
            policies["onnx int8"] = Policy.load(path, threads=1, backend="onnx", precision="int8")
        policy = next(iter(policies.values()))
        emb = np.asarray(policy.index.reconstruct_n(0, n))
        kind = index_type_of(policy.index)
        flat = make_faiss_index(emb, "flat") if kind != "flat" else policy.index
        exact = policy.variant()  # the same policy over the flat index: the search before
        exact.index = flat
        exact._set_options(policy.vinn_options)
        searches = interleaved({"auto": lambda i: policy.neighbours(queries[i % 64], states[i % 64]),
                                "flat": lambda i: exact.neighbours(queries[i % 64], states[i % 64])},
                               args.calls * 5, block=50)
        params = ", ".join(f"{k} {v}" for k, v in search_params(policy.index).items())
        if kind != "flat":
            rec = ", ".join(f"noise {s}: {recall_at_1(policy.index, flat, emb, rng, s):.4f}"
                            for s in (0.3, 0.6))
            row(n, "search", f"ours (auto: {kind} {params})", searches["auto"], f"  recall@1 {rec}")
        row(n, "search", "ours (flat, exact" + (")" if kind != "flat" else "; the auto choice)"),
            searches["flat"])
        orig = OriginalApproach(backbone, spec, emb)
        tq = torch.from_numpy(queries)
        # the original is slow at large N: cap its calls there to keep the bench a few minutes
        orig_calls = args.calls if n <= 10000 else min(args.calls, args.orig_cap)
        orig_search = timed(lambda i: orig.search(tq[i % 64]), orig_calls)
        row(n, "search", "original (norm + full sort)", orig_search)
        acts = interleaved({b: (lambda i, p=p: p.act({"cam_1": images[i % 8]}, states[i % 64]))
                            for b, p in policies.items()}, args.calls)
        for backend, t in acts.items():
            p = policies[backend]
            label = (f"ours, {backend} (ONNX Runtime, numpy prep)" if backend.startswith("onnx") else
                     f"ours, torch (BN folded, {'CL' if p.runtime.channels_last else 'contiguous'})")
            row(n, "act", label, t, f"  ({1 / np.percentile(t, 99):.0f} Hz at p99)")
        orig_act = timed(lambda i: orig.act(images[i % 8]), orig_calls)
        row(n, "act", "original (eager torchvision)", orig_act)
        if n == args.sizes[0] and "onnx" in policies:
            bench_stages(policies, images, states, args.calls)
        if n == args.sizes[0] and args.variants and "torch" in policies:
            tp = policies["torch"]
            other = not tp.runtime.channels_last
            p2 = Policy.load(path, threads=1, channels_last=other, backend="torch")
            t = timed(lambda i: p2.act({"cam_1": images[i % 8]}, states[i % 64]), max(1, args.calls // 2))
            row(n, "act", f"ours, torch ({'CL' if other else 'contiguous'})", t)
            stored = crop_resize(images, CROP, STORED)
            for backend, p in policies.items():
                t = timed(lambda i: p.act({"cam_1": stored[i % 8]}, states[i % 64]), max(1, args.calls // 2))
                row(n, "act", f"ours, {backend} (stored-size input)", t)
        if n == args.fresh_at and args.fresh:
            for backend in args.backends:
                bench_fresh_process(path, backend)
        if n == args.fresh_at and args.serve and "onnx" in policies:
            bench_serve(path, policies["onnx"], images, states, args.calls)
        if n >= args.ivf_from:
            bench_ivf(flat, policy, args.calls, rng)
        print(f"  (load average {os.getloadavg()[0]:.2f} after N={n})")
        shutil.rmtree(path)


def bench_stages(policies, images, states, calls: int) -> None:
    """Where an ONNX-backend act spends its time (each stage timed alone, interleaved)."""
    p = policies["onnx"]
    enc = p._encoder
    frames = [p.frames({"cam_1": im}) for im in images]
    x = [enc.model_input(f) for f in frames]
    emb = [enc.embed(f) for f in frames]
    stages = {"crop + resize (numpy, exact)": lambda i: p.frames({"cam_1": images[i % 8]}),
              "normalise to model input": lambda i: enc.model_input(frames[i % 8]),
              "ONNX Runtime, float32": lambda i: enc.session.run(None, {enc._input: x[i % 8]})}
    if "onnx int8" in policies:
        q = policies["onnx int8"]._encoder
        stages["ONNX Runtime, int8"] = lambda i: q.session.run(None, {q._input: x[i % 8]})
    stages["search + VINN (act_on_embedding)"] = lambda i: p.act_on_embedding(emb[i % 8], states[i % 64])
    for label, t in interleaved(stages, calls).items():
        row(p.num_rows, "stage", label, t)


FRESH = """
import sys, time
t0 = time.perf_counter()
import numpy as np
from holodex_cli.runtime import Policy
t1 = time.perf_counter()
p = Policy.load(sys.argv[1], threads=1, backend=sys.argv[2])
t2 = time.perf_counter()
img = np.random.default_rng(0).integers(0, 256, (%d, %d, 3), dtype=np.uint8)
p.act({"cam_1": img}, np.zeros(%d))
t3 = time.perf_counter()
hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0].split()[1]
print(t1 - t0, t2 - t1, t3 - t2, hwm, "torch" in sys.modules)
""" % (RAW[0], RAW[1], STATE_DIM)


def bench_fresh_process(path: Path, backend: str, runs: int = 3) -> None:
    """Time to first action of a fresh interpreter (median of ``runs``) and its peak RSS."""
    results = []
    for _ in range(runs):
        t = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", FRESH, str(path), backend], capture_output=True,
                             text=True, check=True, cwd=Path(__file__).resolve().parents[1])
        wall = time.perf_counter() - t
        imp, load, first, rss_kb, has_torch = out.stdout.split()  # VmHWM: this process only
        results.append((wall, float(imp), float(load), float(first), int(rss_kb), has_torch))
    wall, imp, load, first, rss_kb, has_torch = sorted(results)[len(results) // 2]
    print(f"  fresh process, {backend:<5}: first action {wall:.2f} s after exec (import runtime "
          f"{imp:.2f} s, load {load:.2f} s, first act {first * 1e3:.0f} ms), peak RSS "
          f"{rss_kb / 1024:.0f} MB, torch imported: {has_torch}  (median of {runs})")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_serve(path: Path, local, images, states, calls: int) -> None:
    """``holodex serve`` (ONNX backend, same core) against the same policy in process."""
    from holodex_cli.runtime import PolicyClient, PolicyTimeout

    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "holodex_cli", "-q", "serve", str(path), "--port",
                             str(port), "--backend", "onnx", "--threads", "1"],
                            cwd=Path(__file__).resolve().parents[1], stderr=subprocess.DEVNULL)
    try:
        client = PolicyClient(f"tcp://127.0.0.1:{port}", timeout_s=0.5)
        deadline = time.monotonic() + 120
        while True:
            try:
                client.info()
                break
            except PolicyTimeout:
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("holodex serve did not start")
        client.timeout_s = 10
        remote = timed(lambda i: client.act({"cam_1": images[i % 8]}, states[i % 64]), calls)
        local_t = timed(lambda i: local.act({"cam_1": images[i % 8]}, states[i % 64]), calls)
        noop = timed(lambda i: client.reset(), calls * 2)
        n = local.num_rows
        row(n, "serve", "act through holodex serve (onnx)", remote)
        row(n, "serve", "act in process (onnx)", local_t)
        row(n, "serve", "reset round trip (no payload)", noop)
        print(f"  serve adds p50 {1e3 * (np.percentile(remote, 50) - np.percentile(local_t, 50)):.2f} ms, "
              f"p99 {1e3 * (np.percentile(remote, 99) - np.percentile(local_t, 99)):.2f} ms per act "
              f"({RAW[0]}x{RAW[1]} image over loopback)")
        client.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def bench_ivf(flat, flat_policy, calls: int, rng) -> None:
    """The previous auto IVF rule (nlist about sqrt N, nprobe 16) and HNSW over the same
    embeddings: search time and recall@1 against the flat one (bench_ivf.py has the whole grid).

    Queries are stored embeddings plus small noise (0.3 of the embeddings' per-dimension spread:
    a live frame near a demo frame); on random
    embeddings this is the easy case for IVF, real embeddings cluster and sit in between.
    """
    from holodex_cli.vinn_core.retrieval import NeighbourSearch

    emb = flat.reconstruct_n(0, flat.ntotal)
    t = time.perf_counter()
    ivf = make_faiss_index(emb, "ivf", ivf_nlist=round(flat.ntotal ** 0.5), ivf_nprobe=16)
    build_s = time.perf_counter() - t
    search = NeighbourSearch(ivf, flat_policy.tables["state"], flat_policy.vinn_options,
                            episode=flat_policy.tables["episode"], next_row=flat_policy.next_row)
    pick = rng.integers(0, flat.ntotal, 256)
    queries = emb[pick] + 0.3 * float(emb.std()) * rng.standard_normal(emb[pick].shape).astype(np.float32)
    state = np.zeros(STATE_DIM)
    times = timed(lambda i: search.search(queries[i % 256], state), calls * 5)
    truth = flat.search(queries, 1)[1][:, 0]
    found = ivf.search(queries, 1)[1][:, 0]
    row(flat.ntotal, "search", f"IVF nlist {ivf.nlist}, nprobe 16 (the previous default)", times,
        f"  recall@1 {np.mean(truth == found):.3f}, built in {build_s:.1f} s")
    del ivf, search
    t = time.perf_counter()
    hnsw = make_faiss_index(emb, "hnsw")
    build_s = time.perf_counter() - t
    search = NeighbourSearch(hnsw, flat_policy.tables["state"], flat_policy.vinn_options,
                            episode=flat_policy.tables["episode"], next_row=flat_policy.next_row)
    times = timed(lambda i: search.search(queries[i % 256], state), calls * 5)
    found = hnsw.search(queries, 1)[1][:, 0]
    row(flat.ntotal, "search", "HNSW M 32, efSearch 64", times,
        f"  recall@1 {np.mean(truth == found):.3f}, built in {build_s:.1f} s")


def bench_build(args, root: Path) -> None:
    from holodex_cli.artifacts import atomic_directory
    from holodex_cli.knn.build import build_index
    from holodex_cli.knn.index_store import IndexConfig
    from holodex_cli.models.encoder_store import camera_preprocess_from_dataset, save_encoder
    from bench._fixtures import make_dataset

    ds = make_dataset(root / "ds", episodes=4, frames=64, size=128)
    torch.manual_seed(0)
    backbone = build_backbone("resnet18")
    spec = EncoderSpec(arch="resnet18", image_size=128, feature_dim=512, cameras=["cam_1"],
                       mean=[0.485, 0.456, 0.406], std=[0.229, 0.224, 0.225],
                       camera_preprocess=camera_preprocess_from_dataset(ds, ["cam_1"]))
    with atomic_directory(root / "enc") as tmp:
        save_encoder(tmp, backbone, spec)
    print(f"index building, ResNet-18 @128 px, {ds.num_frames} frames, batch 64")
    for threads in args.build_threads:
        s = build_index(root / "ds", root / "enc", root / f"idx_{threads}",
                        IndexConfig(batch_size=64, threads=threads))
        print(f"  threads={threads}: {s['frames_per_second']:.1f} frames/s embedded "
              f"({s['embed_seconds']:.2f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--orig-cap", type=int, default=200, help="calls of the original approach above 10k")
    ap.add_argument("--ivf-from", type=int, default=100000, help="also time an IVF index from this size")
    ap.add_argument("--no-variants", dest="variants", action="store_false",
                    help="skip the other memory format and stored-size input (timed at the first size)")
    ap.add_argument("--backends", default="onnx,torch", help="runtime backends to time")
    ap.add_argument("--no-int8", dest="int8", action="store_false",
                    help="skip the int8 encoder (export check and precision='int8' timings)")
    ap.add_argument("--fresh-at", type=int, default=10000,
                    help="size at which to time a fresh process and holodex serve")
    ap.add_argument("--no-fresh", dest="fresh", action="store_false", help="skip the fresh-process figures")
    ap.add_argument("--no-serve", dest="serve", action="store_false", help="skip holodex serve's round trip")
    ap.add_argument("--build-threads", default="1,2")
    ap.add_argument("--skip-build", action="store_true")
    args = ap.parse_args()
    args.sizes = [int(s) for s in args.sizes.split(",") if s]
    args.build_threads = [int(s) for s in args.build_threads.split(",") if s]
    args.backends = [b for b in args.backends.split(",") if b]
    import onnxruntime

    print(f"torch {torch.__version__}, onnxruntime {onnxruntime.__version__}; "
          f"CPU affinity {sorted(os.sched_getaffinity(0))}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          f"(shared cores make every figure noisy)")
    root = Path(tempfile.mkdtemp(prefix="holodex_bench_"))
    try:
        bench_latency(args, root)
        if not args.skip_build:
            bench_build(args, root)
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
