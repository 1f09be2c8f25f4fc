"""What a full ablation grid costs: 4 algorithms x 5 dataset sizes x 3 seeds x 5 k.

    /work/venv/bin/python bench/bench_ablate.py [--workdir DIR] [--steps 30] [--backbone small]

300 (algorithm, size, seed, k) VINN points, but the sweep trains one encoder per (algorithm,
seed) = 12, embeds every frame once per encoder, and scores every size and k from those
embeddings (one FAISS search per size, all k from its prefix). The script runs the grid on a
synthetic dataset (14 episodes: 2 held out per seed, 12 to subsample) with a tiny backbone and
few steps so it finishes in minutes, then reruns it to show resume costs nothing, and prints
the counts and where the time went. Prints figures; asserts nothing. Shared cores make the
figures noisy.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from holodex_cli.ablation import SweepConfig, run_sweep  # noqa: E402
from holodex_cli.ablation.config import head_options  # noqa: E402
from holodex_cli.threads import set_threads  # noqa: E402
from bench._fixtures import make_dataset  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--backbone", default="small")
    ap.add_argument("--image-size", type=int, default=48)
    ap.add_argument("--steps", type=int, default=100, help="encoder steps per training")
    ap.add_argument("--head-dim", type=int, default=256, help="SSL projector/predictor width")
    ap.add_argument("--episodes", type=int, default=14)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--policies", default="vinn", help="add bc-rep / bc to include the baselines")
    ap.add_argument("--threads", type=int, default=None, help="torch/FAISS threads (default: all)")
    args = ap.parse_args()
    if args.threads:
        set_threads(args.threads)

    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-ablate-"))
    work.mkdir(parents=True, exist_ok=True)
    ds, sweep = work / "dataset", work / "sweep"
    shutil.rmtree(ds, ignore_errors=True)
    shutil.rmtree(sweep, ignore_errors=True)
    make_dataset(ds, episodes=args.episodes, frames=args.frames, size=64, state_dim=16, seed=0)
    cfg = SweepConfig(algos=["byol", "simclr", "vicreg", "mocov3"],
                      policies=args.policies.split(","), demos=[1, 2, 5, 10, "all"], seeds=3,
                      k=[1, 3, 5, 10, 20], val_episodes=2, backbone=args.backbone,
                      image_size=args.image_size, encoder_steps=args.steps, encoder_batch_size=32,
                      method_options=head_options(["byol", "simclr", "vicreg", "mocov3"], args.head_dim),
                      bc_steps=50, sim_episodes=0,
                      encoder_options={"num_threads": args.threads} if args.threads else {})
    grid_points = len(cfg.algos) * 5 * cfg.seeds * len(cfg.k)
    print(f"dataset: {args.episodes} episodes x {args.frames} frames at 64 px; backbone "
          f"{args.backbone} at {args.image_size} px, {args.steps} encoder steps, heads "
          f"{args.head_dim} wide; "
          f"grid: {len(cfg.algos)} algos x 5 sizes x {cfg.seeds} seeds x {len(cfg.k)} k = "
          f"{grid_points} VINN points", flush=True)

    t0 = time.perf_counter()
    first = run_sweep(ds, sweep, cfg)
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    again = run_sweep(ds, sweep, cfg)
    resume_wall = time.perf_counter() - t1

    c, tm = first["counters"], first["timings_s"]
    per_training = tm.get("encoder_training", 0.0) / max(c["encoder_trainings"], 1)
    per_pass = tm.get("embedding", 0.0) / max(c["embedding_passes"] + c["reference_embedding_passes"], 1)
    accounted = sum(tm.values())
    print(f"\nfirst run: {wall:.1f} s wall, {first['cells_computed']} cells "
          f"({first['cells_in_grid']} in the grid, incl. random-init and mean-action references)")
    print(f"  encoder trainings: {c['encoder_trainings']}  (one per algorithm x seed)")
    print(f"  embedding passes:  {c['embedding_passes']} trained encoders + "
          f"{c['reference_embedding_passes']} random-init references (one per encoder)")
    print(f"  BC trainings: {c['bc_trainings']}, BC-Rep heads: {c['bc_rep_head_trainings']}")
    print("  where the time went:")
    for name, secs in sorted(tm.items(), key=lambda kv: -kv[1]):
        print(f"    {name:<18} {secs:8.2f} s  {100 * secs / wall:5.1f}%")
    print(f"    {'other (I/O, setup)':<18} {wall - accounted:8.2f} s  "
          f"{100 * (wall - accounted) / wall:5.1f}%")
    naive = grid_points * (per_training + per_pass)
    print(f"  per encoder training {per_training:.2f} s, per embedding pass {per_pass:.2f} s; "
          f"retraining and re-embedding for each of the {grid_points} points would take "
          f"~{naive:.0f} s ({naive / wall:.0f}x this run)")
    print(f"\nrerun (resume): {resume_wall:.1f} s, {again['cells_computed']} cells computed, "
          f"{again['cells_skipped']} skipped, counters {json.dumps(again['counters'])}")
    print(f"sweep: {sweep}")
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
