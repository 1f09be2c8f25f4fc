"""Is the turn left to the post what spin's retrieval misses? (issue 30)

Two probes on a sim-recorded spin dataset:

``closed-loop``: ``pose-nn`` (retrieval by the privileged pose and the joint state, the image
policy's rule) scored as it is and with the post's term taken out of its cost (``--drop goal``:
the handle's angle, the spindle's place and the hand only). If dropping the term costs most of
pose-nn's successes, retrieval has to match how far the post is from the handle ("to go"), not
just the handle.

``offline``: for 500 frames, the nearest frame of the other demos by image embedding, under
variants of the image distance (a crop of the rows below the fingers, the joint-state term
λ·|s - s_i| with both distances scaled by their medians, the backbone's 2 x 2 grid pooled
finer, retrieval restricted to the M demos whose first frame looks most like the query's, or,
privileged, to the 5 demos turning the same way whose post stands nearest), and by privileged
references: the median handle-angle error, the median "to go" error and how
often the picked demo turns the other way.

    python bench/spin_to_go.py closed-loop DATASET --seed 2000 --seed 2500 [--episodes 30]
    python bench/spin_to_go.py offline DATASET --encoder ENC [--encoder ENC2] [--queries 500]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p, d = k / n, 1 + z * z / n
    c, h = (p + z * z / (2 * n)) / d, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def closed_loop(args) -> None:
    from holodex_cli.sim import evaluate
    from holodex_cli.sim.references import reference_policy
    from holodex_cli.sim.tasks import get_task

    task = get_task("spin")
    original = type(task).pose_error

    def without_goal(a, b, obj_a=None, obj_b=None):
        out = original(a, b, obj_a, obj_b)
        if "goal_deg" in out:
            out["cost"] = out["cost"] - out["goal_deg"]
        return out

    for drop in ("none", "goal"):
        type(task).pose_error = staticmethod(without_goal if drop == "goal" else original)
        total, fails = 0, {}
        for seed in args.seed:
            policy = reference_policy("pose-nn", demos=args.dataset)
            res = evaluate.evaluate(policy, "spin", episodes=args.episodes, seed=seed)
            total += res.successes
            for why, n in res.failures.items():
                fails[why] = fails.get(why, 0) + n
            print(f"pose-nn, drop {drop}, seed {seed}: {res.successes}/{args.episodes}", flush=True)
        n = args.episodes * len(args.seed)
        lo, hi = _wilson(total, n)
        print(f"pose-nn, drop {drop}: {total}/{n} [{lo:.2f}-{hi:.2f}]; failures {fails}")
    type(task).pose_error = staticmethod(original)


def offline(args) -> None:
    import cv2
    import torch
    from torch import nn

    from holodex_cli.io.dataset import Dataset
    from holodex_cli.models.embed import embed
    from holodex_cli.models.encoder_store import load_encoder
    from holodex_cli.sim import privileged
    from holodex_cli.sim.tasks import get_task

    ds = Dataset.open(args.dataset)
    task = get_task("spin")
    poses, objects = privileged.dataset_poses(ds), privileged.dataset_objects(ds)
    rows = np.array([r for r in range(ds.num_frames) if poses[r] is not None], dtype=np.int64)
    episode = np.asarray(ds.episode_index)[rows]
    states = np.asarray(ds.states, dtype=np.float64)[rows]
    table = {k: np.array([poses[r][k] for r in rows]) for k in poses[rows[0]]}
    first = {e: int(np.flatnonzero(episode == e)[0]) for e in sorted(set(episode.tolist()))}
    way = np.sign(table["goal"] - table["angle"][[first[e] for e in episode.tolist()]])
    rng = np.random.default_rng(args.seed)
    queries = rng.choice(len(rows), size=min(args.queries, len(rows)), replace=False)
    size = ds.image_shape(ds.cameras[0])[0]

    def embeddings(path: str, crop: tuple[int, int] | None = None, grid: int = 2) -> np.ndarray:
        backbone, spec, _ = load_encoder(path)
        if grid != 2:
            backbone.pool = nn.AdaptiveAvgPool2d(grid)
            backbone.feature_dim = spec.feature_dim = spec.feature_dim // 4 * grid * grid
        parts = []
        for cam in spec.cameras:
            ims = np.asarray(ds.images(cam)[rows])
            if crop is not None:
                ims = np.stack([cv2.resize(np.ascontiguousarray(im[crop[0]:crop[1]]), (size, size),
                                           interpolation=cv2.INTER_AREA) for im in ims])
            parts.append(embed(backbone, spec, torch.from_numpy(ims), 256, "cpu"))
        return np.concatenate(parts, axis=1).astype(np.float64)

    def record(q: int, i: int) -> tuple[float, float, float]:
        e = privileged.pose_error(task, poses[rows[q]], {k: v[[i]] for k, v in table.items()},
                                  objects[rows[q]], [objects[rows[i]]])
        return (float(np.ravel(e["angle_deg"])[0]), float(np.ravel(e["goal_deg"])[0]),
                float(way[i] != way[q]))

    def report(name: str, picks: list) -> None:
        a = np.asarray(picks)
        med = np.median(a, axis=0)
        print(f"  {name:<52} angle {med[0]:5.1f} deg, to go {med[1]:5.1f} deg, "
              f"other way {100 * a[:, 2].mean():4.1f}%", flush=True)

    wrap = lambda x: (x + np.pi) % (2 * np.pi) - np.pi  # noqa: E731

    def by_distance(emb: np.ndarray | None, lam: float = 0.0, demos: int | None = None,
                    by_post: bool = False) -> list:
        picks = []
        for q in queries:
            others = np.flatnonzero(episode != episode[q])
            eq = int(episode[q])
            if demos is not None and by_post:  # privileged: same way, the M nearest posts
                cand = [e for e in first if e != eq and way[first[e]] == way[first[eq]]] or \
                    [e for e in first if e != eq]  # (a tiny set may have no demo turning this way)
                d0 = [abs(wrap(table["goal"][first[e]] - table["goal"][first[eq]])) for e in cand]
                keep = np.asarray(cand)[np.argsort(d0)[:demos]]
                others = np.flatnonzero(np.isin(episode, keep))
            elif demos is not None:  # the M demos whose first frame is nearest the query demo's
                cand = [e for e in first if e != eq]
                d0 = [((emb[first[e]] - emb[first[eq]]) ** 2).sum() for e in cand]
                keep = np.asarray(cand)[np.argsort(d0)[:demos]]
                others = np.flatnonzero(np.isin(episode, keep))
            gap = np.linalg.norm(states[others] - states[q], axis=1)
            d = np.zeros(len(others))
            if emb is not None:
                de = np.sqrt(((emb[others] - emb[q]) ** 2).sum(axis=1))
                d += de / max(np.median(de), 1e-12)
            if lam:
                d += lam * gap / max(np.median(gap), 1e-12)
            picks.append(record(q, int(others[np.argmin(d)])))
        return picks

    print(f"{args.dataset}: {len(rows)} frames of {len(first)} demos; nearest frame of the other demos")
    for path in args.encoder:
        name = Path(path).name
        full = embeddings(path)
        for lam in (0.0, 0.5, 1.0):
            report(f"{name}, state term {lam}", by_distance(full, lam))
        crop = (size * 3 // 8, size)
        report(f"{name}, rows {crop[0]}-{crop[1]} (below the fingers), state term 0.5",
               by_distance(embeddings(path, crop=crop), 0.5))
        report(f"{name}, 4 x 4 grid", by_distance(embeddings(path, grid=4)))
        for m in (10, 3, 1):
            report(f"{name}, within the {m} demo(s) whose first frame is nearest", by_distance(full, demos=m))
        report(f"{name}, within the 5 same-way demos whose post is nearest (privileged)",
               by_distance(full, demos=5, by_post=True))
    report("joint state only", by_distance(None, lam=1.0))
    for name, key in (("privileged: handle angle only", table["angle"]),
                      ("privileged: to go only", table["goal"] - table["angle"])):
        picks = []
        for q in queries:
            others = np.flatnonzero(episode != episode[q])
            picks.append(record(q, int(others[np.argmin(np.abs(wrap(key[others] - key[q])))])))
        report(name, picks)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="probe", required=True)
    c = sub.add_parser("closed-loop")
    c.add_argument("dataset")
    c.add_argument("--seed", type=int, action="append", required=True)
    c.add_argument("--episodes", type=int, default=30)
    o = sub.add_parser("offline")
    o.add_argument("dataset")
    o.add_argument("--encoder", action="append", required=True)
    o.add_argument("--queries", type=int, default=500)
    o.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    (closed_loop if args.probe == "closed-loop" else offline)(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
