"""Which offline figure tracks closed-loop success? Retrieval policies scored both ways.

Every retrieval policy (an encoder's VINN, ``random:ARCH:SIZE`` for a random-init one, and the
sim's ``state-nn`` and ``pose-nn`` references) picks, for each frame of the held-out episodes
(the ablation's split: ``holodex_cli.ablation.protocol``, seed ``--split-seed``), its nearest
frame of a database of training demos (``--demos``: the first N of the seeded order, as the
ablation's dataset sizes). Offline figures, z-scored per joint by the actions of every training
episode, whatever the database's size, as the report does
(``holodex_cli.vinn_core.metrics.retrieval_action_error``):

- ``1-step``: the report's held-out action MSE, ``s[t+k] - s[t]`` with the dataset's skip k;
- ``1-step moving``: the same on the frames whose demonstrated action is at least ``min_step``;
- ``1 s``: over one second, ``s[t+h] - s[t]`` with h = the dataset's rate;
- ``pose``: the privileged object-pose error of the picked frame (mm + degrees, the task's cost),
  where the dataset has the sim's object track (never given to a policy).

Beside them the chance levels of a single-nearest pick: a random database frame (about 2.0 on
this scale) and the mean action (about 1.0). Then every policy runs in the sim with the default
rule over the same database (``--episodes`` per policy, eval ``--seed``), and the script prints
each offline figure's rank (Spearman) and linear (Pearson) correlation with the success rate.

    python bench/offline_vs_closed_loop.py DATASET --task spin --encoder runs/enc \\
        --encoder random:small-spatial:64 --demos 6 --demos 24 --episodes 20 --seed 2000 \\
        [--json out.json]

``--episodes 0`` skips the sim (offline figures only). ``state-nn`` and ``pose-nn`` run in the
sim over the whole dataset (their references take a dataset, not a subset), so they are scored
once, offline with the largest database.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

FIGURES = ("1-step", "1-step moving", "1 s", "pose")


def _rank(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x))
    for v in np.unique(x):  # ties share their mean rank
        r[x == v] = r[x == v].mean()
    return r


def correlations(offline: list[float], success: list[float]) -> tuple[float, float]:
    """(Spearman, Pearson) of an offline error against success; nan when either is constant."""
    a, b = np.asarray(offline, np.float64), np.asarray(success, np.float64)
    if len(a) < 3 or a.std() == 0 or b.std() == 0:
        return float("nan"), float("nan")
    return float(np.corrcoef(_rank(a), _rank(b))[0, 1]), float(np.corrcoef(a, b)[0, 1])


def _pose_cost(task, poses, objects, q_rows, db_rows, joint_weight: float = 0.0,
               states: np.ndarray | None = None) -> np.ndarray:
    """(Q, len(db_rows)) the task's privileged pose cost (+ joint_weight x joint distance)."""
    from holodex_cli.sim import privileged

    table = {k: np.array([poses[r][k] for r in db_rows]) for k in poses[db_rows[0]]}
    objs = [objects[r] for r in db_rows]
    out = np.empty((len(q_rows), len(db_rows)))
    for i, q in enumerate(q_rows):
        out[i] = np.asarray(privileged.pose_error(task, poses[q], table, objects[q], objs)["cost"])
        if joint_weight:
            out[i] += joint_weight * np.linalg.norm(states[db_rows] - states[q], axis=1)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--task", required=True)
    ap.add_argument("--encoder", action="append", default=[],
                    help="encoder directory or random:ARCH:SIZE (repeatable)")
    ap.add_argument("--no-references", action="store_true", help="leave out state-nn and pose-nn")
    ap.add_argument("--demos", type=int, action="append", default=None,
                    help="database size in demos (repeatable; default: every training episode)")
    ap.add_argument("--split-seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=20, help="sim episodes per policy (0: none)")
    ap.add_argument("--seed", type=int, default=2000, help="sim eval seed")
    ap.add_argument("--objects", default="train")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from holodex_cli.ablation import adapters
    from holodex_cli.ablation.protocol import default_val_episodes, make_split
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.runtime import Policy
    from holodex_cli.sim import privileged
    from holodex_cli.sim.ref_pose_nn import JOINT_WEIGHT
    from holodex_cli.sim.references import reference_policy
    from holodex_cli.sim.tasks import get_task
    from holodex_cli.vinn_core.metrics import retrieval_action_error
    from holodex_cli.vinn_core.offline import knn_search
    from holodex_cli.vinn_core.options import VinnOptions
    from vinn_closed_loop import _encoder

    ds = Dataset.open(args.dataset)
    task = get_task(args.task)
    cameras = list(ds.cameras)
    eps = [e.index for e in ds.episodes]
    split = make_split(eps, args.split_seed, default_val_episodes(len(eps)))
    sizes = args.demos or [len(split.train)]
    q_rows = ds.rows(split.val)
    train_rows = ds.rows(sorted(split.train))  # the scale of every size, as the report's
    states = np.asarray(ds.states, np.float64)
    nxt = {"1-step": np.asarray(ds.next_indices()), "1 s": np.asarray(ds.next_indices(max(1, round(ds.hz))))}
    moving = np.linalg.norm(states[nxt["1-step"][q_rows]] - states[q_rows], axis=1) >= VinnOptions.min_step
    poses, objects = privileged.dataset_poses(ds), privileged.dataset_objects(ds)
    has_pose = all(poses[r] is not None for r in range(ds.num_frames))
    print(f"{ds.path}: {len(eps)} episodes, {len(split.val)} held out ({len(q_rows)} frames, "
          f"{int(moving.sum())} moving); 1-step = {ds.skip} frame(s), 1 s = {round(ds.hz)} frames",
          flush=True)

    rows_out = []
    with tempfile.TemporaryDirectory(prefix="holodex-bench-") as tmp:
        encoders = {}
        for spec_text in args.encoder:
            backbone, spec = _encoder(spec_text, ds, cameras, ds.rows(sorted(split.train)), seed=0)
            t0 = time.perf_counter()
            encoders[spec_text] = (backbone, spec, adapters.embed_rows(backbone, spec, ds, cameras))
            print(f"embedded {spec_text} in {time.perf_counter() - t0:.1f} s", flush=True)
        names = list(encoders) + ([] if args.no_references else ["state-nn"] + (["pose-nn"] if has_pose else []))
        for demos in sizes:
            db_rows = ds.rows(split.subset(demos))
            # the references run in the sim over the whole dataset: scored once, at the largest size
            for name in [n for n in names if n in encoders or demos == max(sizes)]:
                if name in encoders:
                    _, _, emb = encoders[name]
                    _, local = knn_search(emb[db_rows], emb[q_rows], 1)
                    pick = db_rows[local[:, 0]]
                elif name == "state-nn":
                    _, local = knn_search(states[db_rows], states[q_rows], 1)
                    pick = db_rows[local[:, 0]]
                else:  # pose-nn: its own cost, privileged pose + JOINT_WEIGHT x joint distance
                    pick = db_rows[np.argmin(_pose_cost(task, poses, objects, q_rows, db_rows,
                                                        JOINT_WEIGHT, states), axis=1)]
                figs = {"1-step": retrieval_action_error(pick, q_rows, db_rows, states, nxt["1-step"],
                                                         scale_rows=train_rows),
                        "1-step moving": retrieval_action_error(pick, q_rows, db_rows, states,
                                                                nxt["1-step"], moving, train_rows),
                        "1 s": retrieval_action_error(pick, q_rows, db_rows, states, nxt["1 s"],
                                                      scale_rows=train_rows)}
                row = {"policy": name, "demos": demos,
                       "offline": {f: round(v["nearest"], 4) for f, v in figs.items()},
                       "chance": {f: {"random_pick": round(v["random_pick"], 4),
                                      "mean_action": round(v["mean_action"], 4)} for f, v in figs.items()}}
                if has_pose:
                    cost = _pose_cost(task, poses, objects, q_rows, db_rows)
                    row["offline"]["pose"] = round(float(np.mean(cost[np.arange(len(q_rows)),
                                                                      np.searchsorted(db_rows, pick)])), 3)
                if args.episodes > 0:
                    t0 = time.perf_counter()
                    if name in encoders:
                        backbone, spec, emb = encoders[name]
                        path = Path(tmp) / f"p{len(rows_out)}"
                        path.mkdir()
                        adapters.write_vinn_policy(path, backbone, spec, ds, cameras, db_rows,
                                                   emb[db_rows], k=1, weighting="nearest",
                                                   temperature=1.0, mode="current",
                                                   source={"bench": name})
                        policy = Policy.load(path)
                    else:
                        policy = reference_policy(name, demos=str(ds.path))
                    r = adapters.sim_evaluate(policy, args.task, args.episodes, args.seed, args.objects)
                    row["sim"] = {"successes": r["successes"], "episodes": r["episodes"],
                                  "failures": r["failures"], "wall_s": round(time.perf_counter() - t0, 1)}
                rows_out.append(row)
                print(json.dumps(row), flush=True)
    print("\nchance levels (single-nearest pick): " + "; ".join(
        f"{f}: random pick {rows_out[-1]['chance'][f]['random_pick']:.2f}, mean action "
        f"{rows_out[-1]['chance'][f]['mean_action']:.2f}" for f in ("1-step", "1-step moving", "1 s")))
    scored = [r for r in rows_out if "sim" in r]
    if len(scored) >= 3:
        rate = [r["sim"]["successes"] / r["sim"]["episodes"] for r in scored]
        print(f"correlation with closed-loop success over {len(scored)} policies x sizes "
              f"(negative = a lower error goes with more success):")
        for f in FIGURES:
            if all(f in r["offline"] for r in scored):
                rho, r_ = correlations([r["offline"][f] for r in scored], rate)
                print(f"  {f:<14} Spearman {rho:+.2f}  Pearson {r_:+.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows_out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
