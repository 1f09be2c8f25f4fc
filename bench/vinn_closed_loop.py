"""Why a VINN policy fails or works in closed loop: encoders x VINN rules on one dataset.

Every encoder embeds the dataset's training episodes once; every rule is a variant of the same
in-memory bundle (``VinnPolicy.variant``), so only the rule differs between rows. Each row is
scored in the sim on the same seeded episodes and prints its success with the 95% Wilson
interval, next to the retrieval diagnostic: at the first control tick, how far the retrieved
demo's (privileged) object pose is from the episode's (``holodex_cli.sim.retrieval_quality``).

    python bench/vinn_closed_loop.py DATASET --task spin --episodes 20 --seed 2000 \\
        --encoder random:small:64 --encoder runs/enc_byol \\
        --rule k=1,buffer=10 --rule k=5 --rule k=1,buffer=10,mode=relative \\
        --rule k=1,buffer=40,min_step=0.1,target=state [--control step]

``--encoder`` is an encoder directory or ``random:ARCH:SIZE`` (random init, the reference a
trained encoder must beat). ``--rule`` takes VINN options as ``name=value`` pairs. With several
encoders (e.g. the same recipe trained with different seeds) or several ``--seed``, the last
lines sum each rule over all of them: a rule compared on one trained encoder decides little
(docs/results.md: the encoder's training seed moves unseen objects as much as a lever does).
Development seeds are < 9000 by convention here; report seeds are 9000 and above.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _parse_rule(text: str) -> dict:
    out = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, _, value = part.partition("=")
        for cast in (int, float):
            try:
                value = cast(value)
                break
            except ValueError:
                continue
        out[name] = value
    return out


def _encoder(spec_text: str, dataset, cameras, train_rows, seed: int):
    from holodex_cli.ablation import adapters
    from holodex_cli.models.bc import RowView
    from holodex_cli.models.frames import STATS_SAMPLE, channel_stats
    from holodex_cli.models.encoder_store import load_encoder

    if spec_text.startswith("random:"):
        _, arch, size = spec_text.split(":")
        mean, std = channel_stats({c: RowView(dataset.images(c), train_rows) for c in cameras},
                                   sample=STATS_SAMPLE, seed=seed)
        backbone, spec = adapters.random_encoder(arch, int(size), list(cameras), dataset, seed, mean, std)
        return backbone, spec
    backbone, spec, _ = load_encoder(spec_text)
    return backbone, spec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--task", required=True)
    ap.add_argument("--encoder", action="append", required=True)
    ap.add_argument("--rule", action="append", default=None)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, action="append", default=None,
                    help="eval seed (repeatable; default 2000)")
    ap.add_argument("--objects", default="train")
    ap.add_argument("--camera", action="append", default=None)
    ap.add_argument("--train-episodes", default=None, help="e.g. 0-23 (default: all)")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    ap.add_argument("--video", default=None, help="an MP4 of the rollouts (first encoder and rule)")
    ap.add_argument("--control", choices=("ramp", "step"), default="ramp",
                    help="how targets reach the PD loop (sim eval's default: ramp; step: the rig "
                         "of the releases before commanded targets)")
    args = ap.parse_args(argv)

    from holodex_cli.ablation import adapters
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.runtime import Policy
    from holodex_cli.sim.evaluate import evaluate
    from holodex_cli.stats import wilson_interval

    ds = Dataset.open(args.dataset)
    cameras = args.camera or list(ds.cameras)  # all of them, as train-encoder's default
    eps = [e.index for e in ds.episodes]
    if args.train_episodes:
        lo, hi = map(int, args.train_episodes.split("-"))
        eps = [e for e in eps if lo <= e <= hi]
    rows = ds.rows(eps)
    rules = [_parse_rule(r) for r in (args.rule or ["k=1,buffer=10"])]
    results = []
    with tempfile.TemporaryDirectory(prefix="holodex-bench-") as tmp:
        for n, enc in enumerate(args.encoder):
            backbone, spec = _encoder(enc, ds, cameras, rows, seed=0)
            emb = adapters.embed_rows(backbone, spec, ds, cameras)
            path = Path(tmp) / f"enc{n}"
            path.mkdir()
            adapters.write_vinn_policy(path, backbone, spec, ds, cameras, rows, emb[rows], k=1,
                                       weighting="nearest", temperature=1.0, mode="current",
                                       source={"bench": enc})
            base = Policy.load(path)
            for rule, seed in itertools.product(rules, args.seed or [2000]):
                policy = base.variant(**rule)
                t0 = time.perf_counter()
                r = evaluate(policy, args.task, episodes=args.episodes, seed=seed,
                             objects=args.objects, demos=args.dataset, ramp=args.control == "ramp",
                             video=args.video if not results else None)
                row = {"encoder": enc, "rule": rule, "seed": seed, "control": r.control,
                       "successes": r.successes,
                       "episodes": r.episodes, "ci95": [round(v, 3) for v in r.ci95],
                       "retrieval": getattr(r, "retrieval", None),
                       "failures": r.failures,
                       "failed": [[o.episode, o.object, o.progress, o.failure]
                                  for o in r.outcomes if not o.success],
                       "success_times_s": sorted(o.time_to_success_s for o in r.outcomes if o.success),
                       "wall_s": round(time.perf_counter() - t0, 1)}
                results.append(row)
                print(json.dumps(row), flush=True)
    if len(results) > len(rules):
        for rule in rules:
            mine = [row for row in results if row["rule"] == rule]
            wins, n = sum(row["successes"] for row in mine), sum(row["episodes"] for row in mine)
            print(json.dumps({"sum_over": f"{len(args.encoder)} encoder(s) x {len(args.seed or [2000])} seed(s)",
                              "rule": rule, "successes": wins, "episodes": n,
                              "ci95": [round(v, 3) for v in wilson_interval(wins, n)]}), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
