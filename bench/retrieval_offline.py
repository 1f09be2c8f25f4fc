"""How well encoders retrieve the object's pose, offline: leave one demo out, against privileged pose.

For a sample of a sim-recorded dataset's frames, the nearest frame of the *other* demos by each
encoder's embedding (all cameras concatenated, as build-index does) is compared with the query in
the object's privileged pose (``holodex_cli.sim.privileged``: mm and degrees of yaw), and in joint
state. Beside the encoders, the same figures for references that need no encoder: the nearest by
joint state alone, the best frame whose joint state is within 0.2 rad of the query's (what a
retrieval that matched the hand could reach at best), the best frame overall, and a random one.
For a task with a goal in the pose (spin's post), each row adds how differently far the post is
from the handle ("to go") and how often the picked frame's demo turns the other way.
A closed-loop run takes minutes per cell; this takes seconds per encoder, to sort out encoders
and embedding variants before scoring them with ``bench/vinn_closed_loop.py``.

    python bench/retrieval_offline.py DATASET --task rotate --encoder runs/enc \\
        --encoder random:small-spatial:64 [--queries 500] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

STATE_RADIUS = 0.2  # rad: "a frame with the same hand" for the hand-constrained best frame


def _summary(picks: list[tuple[float, ...]]) -> str:
    a = np.asarray(picks, dtype=np.float64)
    med, mean = np.median(a, axis=0), np.mean(a, axis=0)
    goal = ""
    if a.shape[1] > 3:  # a task with a goal (spin's post): how far the turn left differs, and the way
        goal = f", to go {med[3]:5.1f} deg (mean {mean[3]:5.1f}), other way {100 * mean[4]:4.1f}%"
    return (f"median {med[0]:5.2f} mm {med[1]:6.2f} deg, state {med[2]:.3f} rad{goal} | "
            f"mean {mean[0]:5.2f} mm {mean[1]:6.2f} deg  ({len(a)} queries)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--task", required=True)
    ap.add_argument("--encoder", action="append", default=[],
                    help="encoder directory or random:ARCH:SIZE (repeatable)")
    ap.add_argument("--queries", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from holodex_cli.ablation import adapters
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.sim import privileged
    from holodex_cli.sim.tasks import get_task
    from vinn_closed_loop import _encoder

    ds = Dataset.open(args.dataset)
    task = get_task(args.task)
    poses, objects = privileged.dataset_poses(ds), privileged.dataset_objects(ds)
    rows = np.array([r for r in range(ds.num_frames) if poses[r] is not None], dtype=np.int64)
    if not len(rows):
        raise SystemExit(f"{args.dataset}: no privileged object track (not a sim recording)")
    episode = np.asarray(ds.episode_index)[rows]
    states = np.asarray(ds.states, dtype=np.float64)[rows]
    table = {k: np.array([poses[r][k] for r in rows]) for k in poses[rows[0]]}
    rng = np.random.default_rng(args.seed)
    queries = rng.choice(len(rows), size=min(args.queries, len(rows)), replace=False)

    way = None  # the way each frame's demo turns (the sign of its post from its start angle)
    if "goal" in table:
        first = {e: int(np.flatnonzero(episode == e)[0]) for e in set(episode.tolist())}
        way = np.sign(table["goal"] - table["angle"][[first[e] for e in episode.tolist()]])

    def errors(q: int, others: np.ndarray) -> tuple[np.ndarray, ...]:
        e = privileged.pose_error(task, poses[rows[q]], {k: v[others] for k, v in table.items()},
                                  objects[rows[q]], [objects[rows[j]] for j in others])
        mm = np.broadcast_to(np.asarray(e.get("position_mm", 0.0), dtype=np.float64), others.shape)
        deg = np.broadcast_to(np.asarray(e.get("yaw_deg", e.get("angle_deg", 0.0)), dtype=np.float64),
                              others.shape)
        extra = ()
        if "goal_deg" in e:  # the turn left, and whether the pick turns the other way
            extra = (np.asarray(e["goal_deg"], dtype=np.float64), (way[others] != way[q]).astype(np.float64))
        return (mm, deg, np.asarray(e["cost"], dtype=np.float64), *extra)

    refs: dict[str, list] = {"joint state only": [], f"best frame, state within {STATE_RADIUS} rad": [],
                             "best frame": [], "random frame": []}
    embeddings = {}
    for spec_text in args.encoder:
        backbone, spec = _encoder(spec_text, ds, list(ds.cameras), rows, seed=0)
        # the encoder's own cameras (one trained on a subset embeds only those, as build-index does)
        embeddings[spec_text] = adapters.embed_rows(backbone, spec, ds, list(spec.cameras))[rows].astype(np.float64)
    picks: dict[str, list] = {name: [] for name in embeddings}
    for q in queries:
        others = np.flatnonzero(episode != episode[q])
        mm, deg, cost, *goal = errors(q, others)
        gap = np.linalg.norm(states[others] - states[q], axis=1)

        def add(into: list, i: int) -> None:
            into.append((mm[i], deg[i], gap[i], *(g[i] for g in goal)))

        for name, emb in embeddings.items():
            add(picks[name], int(np.argmin(((emb[others] - emb[q]) ** 2).sum(axis=1))))
        add(refs["joint state only"], int(np.argmin(gap)))
        near = np.where(gap < STATE_RADIUS, cost, np.inf)
        if np.isfinite(near).any():
            add(refs[f"best frame, state within {STATE_RADIUS} rad"], int(np.argmin(near)))
        add(refs["best frame"], int(np.argmin(cost)))
        add(refs["random frame"], int(rng.integers(len(others))))
    print(f"{args.dataset}: {len(rows)} frames of {len(set(episode.tolist()))} demos, task {task.name}; "
          f"the nearest frame of the other demos, error against the query's privileged pose")
    width = max([len(n) for n in list(picks) + list(refs)] + [10])
    for name, got in list(picks.items()) + list(refs.items()):
        if got:
            print(f"  {name:<{width}}  {_summary(got)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
