"""A sweep on one machine: one process against `--executor ray --jobs 2` (issue 31).

    python bench/ablate_executors.py [--workdir DIR] [--executor ray|submitit] [--jobs 2]
        [--steps 100] [--algos byol,simclr] [--seeds 2] [--threads-too]

Ingests data_samples/sim_spin (30 spin demos, 2 cameras at 64 px), then runs the same small
sweep (`--algos byol,simclr --policies vinn,bc-rep --demos 1,all --seeds 2`: 4 encoder groups
and 2 reference groups) twice in fresh processes: in one process with torch/FAISS at one thread,
and as `--jobs` jobs (each pinned to an equal share of the cores: one thread each on 2 cores).
Prints both wall times (the jobs' includes starting Ray or the local submitit processes), their
ratio, and whether the two sweeps' cells are equal (every figure but the evaluation times).
More jobs than cores (`--jobs 4` on 2) lets Ray start the next job on the core that is free
first, which evens out groups of unequal cost (BYOL's encoders train slower than SimCLR's).
`--threads-too` adds one process at every core's threads. Shared cores make the figures noisy:
the load average before and after is printed beside them. Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._subprocess import run_python  # noqa: E402

# one process, its stages pinned to ``threads`` (the jobs pin themselves the same way)
PINNED = """
import sys
from holodex_cli.ablation.executors.job import pinned_threads
from holodex_cli.cli import main
with pinned_threads(int(sys.argv[1])):
    main(sys.argv[2:])
"""
PLAIN = "import sys\nfrom holodex_cli.cli import main\nmain(sys.argv[2:])\n"


def _cells(sweep: Path) -> dict[str, dict]:
    out = {}
    for p in sorted((sweep / "cells").glob("*.json")):
        c = json.loads(p.read_text())
        out[c["id"]] = {k: v for k, v in c.items() if k != "eval_s"}  # a timing
    return out


def _load() -> str:
    try:
        return " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--executor", default="ray", choices=("ray", "submitit"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--algos", default="byol,simclr")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100, help="encoder steps per training")
    ap.add_argument("--bc-steps", type=int, default=100)
    ap.add_argument("--head-dim", type=int, default=256)
    ap.add_argument("--threads-too", action="store_true",
                    help="also one process at every core's threads")
    args = ap.parse_args()

    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-executors-"))
    work.mkdir(parents=True, exist_ok=True)
    ds = work / "ds"
    if not ds.exists():
        subprocess.run([sys.executable, "-m", "holodex_cli", "-q", "ingest",
                        str(ROOT / "data_samples" / "sim_spin"), "--out", str(ds)], check=True,
                       cwd=ROOT)
    sweep_args = ["--algos", args.algos, "--policies", "vinn,bc-rep", "--demos", "1,all",
                  "--seeds", str(args.seeds), "--k", "1,3,5", "--steps", str(args.steps),
                  "--head-dim", str(args.head_dim), "--bc-steps", str(args.bc_steps),
                  "--sim-episodes", "0", "--json"]
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    jobs_args = ["--executor", args.executor, "--jobs", str(args.jobs)]
    if args.executor == "submitit":
        jobs_args += ["--submitit-cluster", "local"]
    runs = [("one process, 1 thread", PINNED, "1", []),
            (f"{args.executor}, {args.jobs} jobs x {max(1, cpus // args.jobs)} thread(s)", PLAIN,
             "0", jobs_args)]
    if args.threads_too:
        runs.insert(1, (f"one process, {cpus} threads", PINNED, str(cpus), []))
    print(f"sweep: holodex ablate DS {' '.join(sweep_args[:-1])}  (DS: data_samples/sim_spin, "
          f"ingested); {cpus} CPUs; load average {_load()}", flush=True)
    walls, sweeps = [], []
    for name, code, threads, extra in runs:
        out = work / f"sweep-{len(walls)}"
        shutil.rmtree(out, ignore_errors=True)
        t = time.perf_counter()
        m = run_python(code, threads, "-q", "ablate", str(ds), "--out", str(out), *sweep_args,
                       *extra)
        wall = time.perf_counter() - t
        s = json.loads(m.stdout)
        walls.append(wall)
        sweeps.append(out)
        print(f"  {name:<34} {wall:7.1f} s wall  ({s['cells_computed']} cells, encoder "
              f"trainings: {s['counters']['encoder_trainings']}; load average now {_load()})",
              flush=True)
    ratio = walls[0] / walls[-1]
    print(f"speed-up of {args.jobs} jobs over one 1-thread process: {ratio:.2f}x (wall time ratio; "
          f"goal >= 1.6x on 2 cores)")
    if args.threads_too:
        print(f"one process ({cpus} threads) / {args.jobs} jobs: {walls[1] / walls[-1]:.2f}x")
    same = _cells(sweeps[0]) == _cells(sweeps[-1])
    print(f"cells equal between the 1-thread process and the jobs (all but eval_s): {same}")
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
