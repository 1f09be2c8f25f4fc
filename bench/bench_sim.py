"""Speed of the simulated rig: recording and closed-loop scoring.

Prints, for recording, the wall and CPU seconds to record one 30 s episode (3 cameras,
128x128, depth on cam_1) and teacher episodes per minute; for scoring, episodes per minute of
the teacher and random references through the evaluation loop, with the targets ramped over
each tick (the default) and stepped once per tick (the baseline, in the same run). Run:

    python bench/bench_sim.py [--size 128] [--episodes 4] [--eval-tasks touch,spin,rotate] [--eval-only]

Figures depend on the machine's load; CPU seconds are less sensitive to other processes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--task", default="spin")
    ap.add_argument("--eval-tasks", default="touch,spin,rotate", help="comma-separated tasks to score")
    ap.add_argument("--eval-only", action="store_true", help="skip the recording figures")
    args = ap.parse_args()

    from holodex_cli.sim import gl
    from holodex_cli.sim.evaluate import evaluate, reference_policy
    from holodex_cli.sim.recorder import RecordConfig, record

    print(f"rendering backend: {gl.select_backend()}")
    if not args.eval_only:
        _record_figures(args, record, RecordConfig)
    for task in args.eval_tasks.split(","):
        for name in ("teacher", "random"):
            for ramp in (True, False):
                res, wall, cpu = _timed(lambda: evaluate(reference_policy(name), task, ramp=ramp,
                                                         episodes=args.episodes, seed=1000))
                sim_s = sum(o.duration_s for o in res.outcomes)
                print(f"eval {task} {name} ({res.control}): {args.episodes} episodes ({sim_s:.0f} s "
                      f"simulated) in {wall:.1f} s wall / {cpu:.1f} s CPU = {60 * args.episodes / wall:.1f} "
                      f"episodes/min, {sim_s / cpu:.1f}x real time per CPU s "
                      f"(success {res.successes}/{res.episodes})")


def _record_figures(args, record, RecordConfig) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = RecordConfig(task=args.task, episodes=1, image_size=args.size, min_duration_s=30.0)
        record(RecordConfig(task="touch", episodes=1, image_size=32), Path(tmp) / "warm")
        m, wall, cpu = _timed(lambda: record(cfg, Path(tmp) / "long"))
        sim_s = m["episodes"][0]["duration_s"]
        print(f"record: one {sim_s:.1f} s episode, 3 cameras {args.size}x{args.size} + depth: "
              f"{wall:.2f} s wall, {cpu:.2f} s CPU ({sim_s / wall:.1f}x real time)")
        for task in ("touch", "spin"):
            cfg = RecordConfig(task=task, episodes=args.episodes, image_size=args.size)
            m, wall, cpu = _timed(lambda: record(cfg, Path(tmp) / f"rec_{task}"))
            size = sum(p.stat().st_size for p in (Path(tmp) / f"rec_{task}").glob("*.mcap"))
            mean_s = sum(e["duration_s"] for e in m["episodes"]) / len(m["episodes"])
            print(f"record {task}: {args.episodes} teacher episodes (mean {mean_s:.1f} s) in "
                  f"{wall:.1f} s wall / {cpu:.1f} s CPU = {60 * args.episodes / wall:.1f} "
                  f"episodes/min; {size / args.episodes / 1e6:.2f} MB per episode")


if __name__ == "__main__":
    main()
