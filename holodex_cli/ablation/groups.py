"""Computing a group's cells: train or load its encoder, embed once, then every cell.

An encoder group trains one encoder (on all training episodes of its seed), embeds every frame
once and scores all its dataset sizes and k values from those embeddings; BC-Rep heads are
trained on the same cached features (the frozen encoder in eval mode is a fixed function).
"""

from __future__ import annotations

import contextlib
import logging
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from holodex_cli.ablation import adapters
from holodex_cli.vinn_core import metrics
from holodex_cli.ablation.config import MEAN_POLICY, RANDOM_ENCODER, SIM_REFERENCES
from holodex_cli.ablation.context import SweepContext
from holodex_cli.ablation.grid import Cell, Group
from holodex_cli.ablation.protocol import action_targets, derived_seed
from holodex_cli.artifacts import MANIFEST, atomic_directory
from holodex_cli.models.bc import BCConfig, RowView, bc_data, predict_bc, train_bc
from holodex_cli.models.frames import STATS_SAMPLE, channel_stats
from holodex_cli.progress import ProgressTask, renamed, set_eta

log = logging.getLogger(__name__)
STRIP_NEIGHBOURS = 5  # neighbours shown per held-out frame in the report's strips
# the sweep's ETA: a group's setup (its encoder's training and embedding pass) is timed apart
# from its cells, which do not repeat it (progress.KindClock)
ENCODER_SETUP, RANDOM_SETUP = "encoder setup", "random-encoder setup"
SETUP_KINDS = (ENCODER_SETUP, RANDOM_SETUP)


def clock_plan(groups_pending: list[tuple[Group, list[Cell]]]) -> dict[str, int]:
    """{kind: how many} of the timed units ahead: one setup per group that has work (its
    encoder, or the random encoder where VINN cells need its embeddings), one per cell."""
    plan: dict[str, int] = {}
    for group, pending in groups_pending:
        if not pending:
            continue
        setup = {"encoder": ENCODER_SETUP, "reference": RANDOM_SETUP}.get(group.kind)
        if setup == RANDOM_SETUP and not any(_needs_embeddings(c) for c in pending):
            setup = None
        if setup is not None:
            plan[setup] = plan.get(setup, 0) + 1
        for cell in pending:
            plan[cell.policy] = plan.get(cell.policy, 0) + 1
    return plan


def _needs_embeddings(cell: Cell) -> bool:
    return cell.policy != MEAN_POLICY and cell.policy not in SIM_REFERENCES


def run_group(ctx: SweepContext, group: Group, pending: list[Cell], task: ProgressTask) -> None:
    if group.kind == "encoder":
        _encoder_group(ctx, group, pending, task)
    elif group.kind == "reference":
        _reference_group(ctx, group, pending, task)
    elif group.kind == "bc":
        _bc_group(ctx, pending, task)
    elif group.kind == "peer":
        for cell in pending:
            _finish(ctx, _peer_cell(ctx, cell), task)
    else:  # pragma: no cover - build_groups makes only these
        raise ValueError(f"unknown group kind {group.kind}")


# -- groups ----------------------------------------------------------------------------------------
def _encoder_group(ctx: SweepContext, group: Group, pending: list[Cell], task: ProgressTask) -> None:
    name = f"{group.algo}-s{group.seed}"
    enc_dir = ctx.store.encoder_dir(name)
    passes = ctx.counters["encoder_trainings"] + ctx.counters["embedding_passes"]
    if not (enc_dir / MANIFEST).is_file():
        log.info("training %s encoder for seed %d", group.algo, group.seed)
        with ctx.timed("encoder_training"):
            adapters.train_encoder(ctx.dataset_path, group.algo, group.seed,
                                   sorted(ctx.seeds[group.seed].split.train), ctx.cameras,
                                   ctx.config, enc_dir,
                                   progress=ctx.progress)
        ctx.counters["encoder_trainings"] += 1
    if not (ctx.store.path / "curves" / f"{name}.json").is_file():
        curve = adapters.encoder_curve(enc_dir)
        if curve is not None:
            ctx.store.write_curve(name, curve)
    backbone, spec, manifest = adapters.load_trained_encoder(enc_dir)
    emb = _embeddings(ctx, name, backbone, spec, "embedding_passes",
                      key=str(manifest.get("weights_sha256")))
    if ctx.counters["encoder_trainings"] + ctx.counters["embedding_passes"] > passes:
        ctx.clock.lap(ENCODER_SETUP)
    else:  # trained and embedded by an earlier run: no setup to time
        ctx.clock.skip(ENCODER_SETUP)
    for cell in pending:
        if cell.policy == "vinn":
            record = _vinn_cell(ctx, cell, emb, backbone, spec)
        else:
            record = _bc_rep_cell(ctx, cell, emb, backbone, spec)
        _finish(ctx, record, task)


def _reference_group(ctx: SweepContext, group: Group, pending: list[Cell], task: ProgressTask) -> None:
    name = f"random-s{group.seed}"
    sd = ctx.seeds[group.seed]
    cfg = ctx.config
    # normalisation from training frames only, as a trained encoder's would be
    mean, std = channel_stats({c: RowView(ctx.dataset.images(c), sd.train_rows) for c in ctx.cameras},
                              sample=STATS_SAMPLE, seed=group.seed)
    init_seed = derived_seed(group.seed, "random-encoder")
    stage = cfg.encoder_options.get("input_stage", "rgb")  # the trained encoders' stage
    backbone, spec = adapters.random_encoder(cfg.backbone, cfg.image_size, ctx.cameras, ctx.dataset,
                                             init_seed, mean, std, stage)
    enc_dir = ctx.store.encoder_dir(name)
    if RANDOM_ENCODER in cfg.algos and not (enc_dir / MANIFEST).is_file():
        # `algos` names it: save the very encoder these cells use (index / export it like any)
        adapters.save_random_encoder(enc_dir, backbone, spec, init_seed, ctx.dataset_path,
                                     sorted(sd.split.train))
    emb = None
    if any(_needs_embeddings(c) for c in pending):
        passes = ctx.counters["reference_embedding_passes"]
        emb = _embeddings(ctx, name, backbone, spec, "reference_embedding_passes",
                          key=f"random-init {spec.arch} {spec.image_size} seed {group.seed}"
                              + ("" if stage == "rgb" else f" {stage}"),
                          description=f"embedding frames (random encoder, seed {group.seed})")
        if ctx.counters["reference_embedding_passes"] > passes:
            ctx.clock.lap(RANDOM_SETUP)
        else:
            ctx.clock.skip(RANDOM_SETUP)
    for cell in pending:
        if cell.policy == MEAN_POLICY:
            record = _mean_cell(ctx, cell)
        elif cell.policy in SIM_REFERENCES:
            record = _sim_reference_cell(ctx, cell)
        else:
            record = _vinn_cell(ctx, cell, emb, backbone, spec)
        _finish(ctx, record, task)


def _bc_group(ctx: SweepContext, pending: list[Cell], task: ProgressTask) -> None:
    for cell in pending:
        _finish(ctx, _bc_cell(ctx, cell), task)


# -- cells -------------------------------------------------------------------------------------------
def _vinn_cell(ctx: SweepContext, cell: Cell, emb: np.ndarray, backbone: Any, spec: Any) -> dict:
    rec, db_rows = _base(ctx, cell)
    sd = ctx.seeds[cell.seed]
    cfg = ctx.config
    t0 = time.perf_counter()
    with ctx.timed("offline_eval"):
        ev = metrics.vinn_offline(emb, db_rows, sd.val_rows, ctx.states, ctx.next_index, cfg.k,
                                  sd.scale, weighting=cfg.weighting, temperature=cfg.temperature,
                                  mode=cfg.offline_mode)
    k = cfg.resolved_policy_k()
    rec.update(k=k, mse=ev.mse[k], mse_by_k={str(kk): v for kk, v in ev.mse.items()},
               one_second=metrics.one_second_error(ctx.dataset, ev.neighbours[:, 0], sd.val_rows,
                                                   db_rows, sd.train_rows),
               eval_s=round(time.perf_counter() - t0, 4))
    if cell.seed == ctx.first_seed and cell.demos == ctx.largest_size:
        rec["neighbours"] = _save_strip(ctx, cell, ev)
    _policy_and_sim(ctx, cell, rec, lambda d, src: adapters.write_vinn_policy(
        d, backbone, spec, ctx.dataset, ctx.cameras, db_rows, emb[db_rows], k=k,
        weighting=cfg.weighting, temperature=cfg.temperature, mode=cfg.sim_mode,
        buffer=cfg.buffer, min_step=cfg.min_step, target=cfg.target, source=src))
    return rec


def _bc_config(ctx: SweepContext, cell: Cell) -> BCConfig:
    c = ctx.config
    return BCConfig(arch=c.backbone, image_size=c.image_size, steps=c.bc_steps, epochs=c.bc_epochs,
                    batch_size=c.bc_batch_size, lr=c.bc_lr, use_state=c.bc_use_state,
                    seed=derived_seed(cell.seed, cell.id), device=c.device)


def _bc_rep_cell(ctx: SweepContext, cell: Cell, emb: np.ndarray, backbone: Any, spec: Any) -> dict:
    rec, db_rows = _base(ctx, cell)
    sd = ctx.seeds[cell.seed]
    data = bc_data(ctx.dataset, db_rows, ctx.cameras)
    with ctx.timed("bc_rep_training"):
        model = train_bc(data, _bc_config(ctx, cell), encoder=backbone, encoder_spec=spec,
                         features=emb[db_rows], progress=ctx.progress,
                         description=f"BC-Rep head {cell.id}")
    ctx.counters["bc_rep_head_trainings"] += 1
    with ctx.timed("offline_eval"):
        pred = predict_bc(model, None, ctx.states[sd.val_rows], features=emb[sd.val_rows])
    return _finish_bc_cell(ctx, cell, rec, model, pred)


def _finish_bc_cell(ctx: SweepContext, cell: Cell, rec: dict, model: Any,
                    pred: np.ndarray) -> dict:
    """Score a trained BC/BC-Rep head's held-out predictions, then export and sim-score it."""
    sd = ctx.seeds[cell.seed]
    rec.update(mse=metrics.zscored_mse(pred, sd.val_targets, sd.scale),
               train_loss=model.curve[-1]["loss"])
    _policy_and_sim(ctx, cell, rec,
                    lambda d, src: adapters.write_bc_policy(d, model, ctx.dataset, src))
    return rec


def _bc_cell(ctx: SweepContext, cell: Cell) -> dict:
    rec, db_rows = _base(ctx, cell)
    sd = ctx.seeds[cell.seed]
    data = bc_data(ctx.dataset, db_rows, ctx.cameras)
    with ctx.timed("bc_training"):
        model = train_bc(data, _bc_config(ctx, cell), progress=ctx.progress,
                         description=f"BC seed {cell.seed}, {cell.demos} demos")
    ctx.counters["bc_trainings"] += 1
    with ctx.timed("offline_eval"):
        pred = predict_bc(model, {c: RowView(ctx.dataset.images(c), sd.val_rows) for c in ctx.cameras},
                          ctx.states[sd.val_rows])
    return _finish_bc_cell(ctx, cell, rec, model, pred)


def _peer_cell(ctx: SweepContext, cell: Cell) -> dict:
    """LeRobot's ACT / Diffusion Policy trained on the cell's demos (``train-policy``'s loop and
    defaults, the sweep's steps and batch), then scored in the sim through the folder it wrote,
    as ``holodex sim eval`` loads it. No held-out error: its one-frame absolute target is not the
    sweep's s[t+k] - s[t] (``mse`` None)."""
    from holodex_cli.peers.config import PeerConfig
    from holodex_cli.peers.policy import LeRobotPolicy
    from holodex_cli.peers.train import train_peer

    rec, _ = _base(ctx, cell)
    cfg = ctx.config
    rec["mse"], rec["sim"] = None, None
    with contextlib.ExitStack() as stack:
        if cfg.keep_policies:
            out = ctx.store.path / "policies" / cell.id
            rec["policy_bundle"] = out.relative_to(ctx.store.path).as_posix()
        else:
            out = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="holodex-peer-"))) / "policy"
        peer = PeerConfig(dataset=str(ctx.dataset_path), out=str(out), policy=cell.policy,
                          steps=cfg.peer_steps, batch_size=cfg.peer_batch_size,
                          episodes=list(rec["train_episodes"]), seed=derived_seed(cell.seed, cell.id),
                          device=cfg.device, checkpoint_every=0, overwrite=True)
        with ctx.timed("peer_training"):
            result = train_peer(peer, progress=renamed(ctx.progress, f"{cell.policy} {cell.id}"))
        ctx.counters["peer_trainings"] += 1
        rec.update(train_loss=result.final_loss, train_seconds=result.train_seconds,
                   steps=result.steps, parameters=result.parameters)
        if ctx.sim_task is None or cfg.sim_episodes <= 0:
            return rec
        with ctx.timed("sim"):
            rec["sim"] = _score(ctx, cell, LeRobotPolicy(out, device=cfg.device))
    return rec


def _mean_cell(ctx: SweepContext, cell: Cell) -> dict:
    rec, db_rows = _base(ctx, cell)
    sd = ctx.seeds[cell.seed]
    train_actions = action_targets(ctx.states, ctx.next_index, db_rows)
    rec["mse"] = metrics.mean_action_mse(train_actions, sd.val_targets, sd.scale)
    rec["sim"] = None
    return rec


def _sim_reference_cell(ctx: SweepContext, cell: Cell) -> dict:
    """The sim's scripted teacher or a random policy on the same episodes as every policy."""
    cfg = ctx.config
    rec = {"id": cell.id, "seed": cell.seed, "algo": cell.algo, "policy": cell.policy,
           "demos": 0, "demos_label": "-", "mse": None,
           "protocol": ctx.store.manifest.get("protocol_fingerprint")}
    seed = derived_seed(cell.seed, "sim")
    out: dict[str, Any] = {"task": ctx.sim_task}
    policy = adapters.sim_reference(cell.policy, ctx.dataset_path)
    with ctx.timed("sim"):
        for objects in ("train", "unseen") if cfg.sim_unseen else ("train",):
            out[objects] = adapters.sim_evaluate(policy, ctx.sim_task, cfg.sim_episodes, seed, objects,
                                                 progress=_closed_loop(ctx, cell, objects),
                                                 control=cfg.sim_control)
            ctx.counters["sim_reference_evaluations"] += 1
    rec["sim"] = out
    return rec


# -- helpers ---------------------------------------------------------------------------------------
def _base(ctx: SweepContext, cell: Cell) -> tuple[dict[str, Any], np.ndarray]:
    sd = ctx.seeds[cell.seed]
    episodes = sd.split.subset(cell.demos)
    db_rows = ctx.dataset.rows(episodes)
    rec = {"id": cell.id, "seed": cell.seed, "algo": cell.algo, "policy": cell.policy,
           "demos": cell.demos, "demos_label": cell.demos_label or str(cell.demos),
           "train_episodes": episodes, "val_episodes": list(sd.split.val),
           "db_frames": int(len(db_rows)), "val_frames": int(len(sd.val_rows)),
           "protocol": ctx.store.manifest.get("protocol_fingerprint")}
    return rec, db_rows


def _finish(ctx: SweepContext, record: dict[str, Any], task: ProgressTask) -> None:
    ctx.store.write_cell(record)
    ctx.counters["cells_computed"] += 1
    ctx.clock.lap(record["policy"])
    set_eta(task, ctx.clock.eta())
    task.advance(1, cell=record["id"])


def _closed_loop(ctx: SweepContext, cell: Cell, objects: str):
    """The progress of one closed-loop evaluation, named as a stage of the sweep (a bar, or a
    plain line every few seconds off a terminal: never a long silence)."""
    return renamed(ctx.progress, f"closed loop {cell.id}, {objects} objects")


def _policy_and_sim(ctx: SweepContext, cell: Cell, rec: dict[str, Any],
                    write: Callable[[Path, dict[str, Any]], None]) -> None:
    """Export the cell's policy bundle when it is kept or scored, then score it in the sim.

    The sim scores the exported bundle through the runtime, exactly what a robot would load.
    """
    cfg = ctx.config
    rec["sim"] = None
    score = ctx.sim_task is not None and cfg.sim_episodes > 0
    if not (score or cfg.keep_policies):
        return
    source = {"sweep": {"path": str(ctx.store.path.resolve()), "cell": cell.id},
              "dataset": {"path": str(Path(ctx.dataset_path).resolve()),
                          "manifest_sha256": ctx.store.manifest["dataset"].get("sha256")}}
    with contextlib.ExitStack() as stack:
        with ctx.timed("export"):
            if cfg.keep_policies:
                path = ctx.store.path / "policies" / cell.id
                with atomic_directory(path, overwrite=True) as tmp:
                    write(tmp, source)
                rec["policy_bundle"] = path.relative_to(ctx.store.path).as_posix()
            else:
                tmpdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="holodex-cell-")))
                path = tmpdir / "policy"
                path.mkdir()
                write(path, source)
            ctx.counters["policy_exports"] += 1
        if not score:
            return
        with ctx.timed("sim"):
            rec["sim"] = _score(ctx, cell, adapters.load_policy(path))


def _score(ctx: SweepContext, cell: Cell, policy: Any) -> dict[str, Any]:
    """A cell's policy in closed loop on training (and unseen) objects: the same episodes for
    every policy of a seed."""
    cfg = ctx.config
    seed = derived_seed(cell.seed, "sim")
    out: dict[str, Any] = {"task": ctx.sim_task}
    for objects in ("train", "unseen") if cfg.sim_unseen else ("train",):
        out[objects] = adapters.sim_evaluate(policy, ctx.sim_task, cfg.sim_episodes, seed, objects,
                                             progress=_closed_loop(ctx, cell, objects),
                                             control=cfg.sim_control)
        ctx.counters["sim_evaluations"] += 1
    return out


def _save_strip(ctx: SweepContext, cell: Cell, ev: metrics.VinnEval) -> str:
    """A few held-out frames and their retrieved neighbours, for the report's strips."""
    sd = ctx.seeds[cell.seed]
    q = min(ctx.config.neighbour_queries, len(sd.val_rows))
    picks = np.unique(np.linspace(0, len(sd.val_rows) - 1, q).round().astype(int))
    cam = ctx.cameras[0]
    frames = ctx.dataset.images(cam)
    show = min(STRIP_NEIGHBOURS, ev.neighbours.shape[1])
    nb = ev.neighbours[picks, :show]
    query_rows = sd.val_rows[picks]
    nb_imgs = np.zeros((len(picks), show, *frames.shape[1:]), dtype=np.uint8)
    valid = nb >= 0
    nb_imgs[valid] = np.asarray(frames[nb[valid]])
    ep_index = np.asarray(ctx.dataset.episode_index)
    starts = {e.index: e.start for e in ctx.dataset.episodes}

    def frame_no(rows: np.ndarray) -> np.ndarray:
        safe = np.maximum(rows, 0)
        return np.where(rows >= 0, safe - np.vectorize(starts.get)(ep_index[safe]), -1)

    return ctx.store.write_neighbours(
        cell.id, camera=np.array(cam), query_rows=query_rows,
        query_images=np.asarray(frames[query_rows]), query_episode=ep_index[query_rows],
        query_frame=frame_no(query_rows), neighbour_rows=nb, neighbour_images=nb_imgs,
        neighbour_episode=np.where(nb >= 0, ep_index[np.maximum(nb, 0)], -1),
        neighbour_frame=frame_no(nb), distances=ev.distances[picks, :show])


def _embeddings(ctx: SweepContext, name: str, backbone: Any, spec: Any, counter: str,
                key: str, description: str | None = None) -> np.ndarray:
    """One embedding per dataset row, from the cache when ``key`` (the encoder) matches."""
    emb = ctx.store.load_embeddings(name, ctx.dataset.num_frames, key)
    if emb is None:
        with ctx.timed("embedding"):
            emb = adapters.embed_rows(backbone, spec, ctx.dataset, ctx.cameras,
                                      device=ctx.config.device,
                                      progress=renamed(ctx.progress,
                                                       description or f"embedding frames ({name})"))
        ctx.store.save_embeddings(name, emb, key)
        ctx.counters[counter] += 1
    return emb
