"""``holodex ablate``: run (a shard of) a sweep into a resumable sweep directory."""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

from holodex_cli.ablation import adapters
from holodex_cli.ablation.config import SweepConfig
from holodex_cli.ablation.context import SweepContext, make_seed_data
from holodex_cli.ablation.grid import build_groups, seed_values, shard_groups
from holodex_cli.ablation.groups import SETUP_KINDS, clock_plan, run_group
from holodex_cli.ablation.protocol import (check_split_sizes, default_val_episodes, make_split,
                                           resolve_demos)
from holodex_cli.ablation.store import SweepStore
from holodex_cli.artifacts import provenance
from holodex_cli.errors import UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.progress import KindClock, ProgressFactory, null_progress
from holodex_cli.vinn_core.options import VinnOptions

log = logging.getLogger(__name__)


def _resolve_sim(config: SweepConfig, dataset: Dataset) -> tuple[str | None, str]:
    """(sim task or None, a note saying why) for this run."""
    explicit = config.sim_task
    task = explicit or adapters.dataset_sim_task(dataset)
    if task is None:
        return None, "no sim task (the dataset was not recorded by the sim; see `sim_task`)"
    if config.sim_episodes == 0:
        return None, "closed-loop scoring off (`sim_episodes` 0)"
    reason = adapters.sim_unavailable_reason()
    if reason is not None:
        if explicit:
            raise UsageError(f"`sim_task` {explicit} needs the sim: {reason}")
        log.warning("dataset was recorded from sim task %s but %s; skipping closed-loop scores",
                    task, reason)
        return None, reason
    adapters.check_sim_task(task, config.cameras or [], dataset.joint_names)
    return task, f"closed-loop scores on sim task {task}"


def prepare(dataset_path: str | Path, config: SweepConfig) -> tuple[Dataset, SweepConfig, list, str]:
    """Open the dataset and resolve every default of ``config`` against it (validated)."""
    config = dataclasses.replace(config).validate()
    dataset = Dataset.open(dataset_path)
    config.cameras = list(dict.fromkeys(config.cameras or dataset.cameras))
    for cam in config.cameras:
        dataset.camera(cam)  # UsageError naming the dataset's cameras
    n_eps = len(dataset.episodes)
    if config.val_episodes is None:
        config.val_episodes = default_val_episodes(n_eps)
    n_train = check_split_sizes(n_eps, config.val_episodes, config.demos, dataset.path)
    sizes = resolve_demos(config.demos, n_train)
    if config.policy_k is not None and config.policy_k not in config.k:
        raise UsageError(f"`policy_k` {config.policy_k} must be one of `k` {config.k}")
    try:  # before any cell: the VINN bundles would refuse it
        VinnOptions(target=config.target).target_source(dataset.commands is not None)
    except ValueError as e:
        raise UsageError(str(e), path=dataset.path) from None
    config.sim_task, sim_note = _resolve_sim(config, dataset)
    return dataset, config, sizes, sim_note


def sweep_fields(dataset_path: str | Path, config: SweepConfig, command: str | None
                 ) -> tuple[Dataset, SweepConfig, list, dict, dict[str, Any]]:
    """(dataset, resolved config, sizes, splits per seed, the manifest's fields) of a sweep: what
    ``run_sweep`` and the executors' parent (``executors.base``) write, from one place."""
    dataset, config, sizes, sim_note = prepare(dataset_path, config)
    episodes = [e.index for e in dataset.episodes]
    splits = {s: make_split(episodes, s, config.val_episodes) for s in seed_values(config)}
    fields = {
        "config": dataclasses.asdict(config),
        "protocol": config.protocol(),
        "protocol_fingerprint": config.fingerprint(),
        "dataset": {"path": str(Path(dataset_path).resolve()),
                    "sha256": provenance(None, {"d": dataset_path})["inputs"]["d"].get("sha256"),
                    "num_episodes": len(episodes), "num_frames": dataset.num_frames},
        "splits": {str(s): dataclasses.asdict(sp) for s, sp in splits.items()},
        "sizes": [{"demos": d, "label": label} for d, label in sizes],
        "sim": {"task": config.sim_task, "note": sim_note},
        "provenance": provenance(command, {"dataset": dataset_path}),
    }
    return dataset, config, sizes, splits, fields


def run_sweep(dataset_path: str | Path, out: str | Path, config: SweepConfig, *,
              shard: tuple[int, int] | None = None, overwrite: bool = False,
              progress: ProgressFactory = null_progress, command: str | None = None
              ) -> dict[str, Any]:
    """Run every cell of ``config``'s grid (or of shard ``(i, n)``) not yet in ``out``.

    Returns a summary: cells computed/skipped, encoder trainings, embedding passes, BC
    trainings, time per phase, and the results file.
    """
    t_start = time.perf_counter()
    dataset, config, sizes, splits, fields = sweep_fields(dataset_path, config, command)
    store, resumed = SweepStore.create_or_resume(out, fields, overwrite=overwrite)
    ctx = SweepContext(dataset=dataset, dataset_path=Path(dataset_path), config=config, store=store,
                       cameras=config.cameras, sizes=sizes, seeds={}, sim_task=config.sim_task,
                       progress=progress)
    ctx.seeds = {s: make_seed_data(dataset, sp, ctx.states, ctx.next_index)
                 for s, sp in splits.items()}

    groups = build_groups(config, sizes)
    mine = shard_groups(groups, shard)
    pending = {g.id: [c for c in g.cells if not store.has_cell(c.id)] for g in mine}
    in_shard = sum(len(g.cells) for g in mine)
    todo = sum(len(v) for v in pending.values())
    if shard is not None and not mine:
        log.warning("shard %d/%d has no work: the grid has only %d groups", *shard, len(groups))
    log.info("%d cells in %s, %d already done", in_shard,
             f"shard {shard[0]}/{shard[1]}" if shard else "the sweep", in_shard - todo)
    ctx.clock = KindClock(clock_plan([(g, pending[g.id]) for g in mine]), SETUP_KINDS)
    with progress("ablate", total=todo, unit="cell") as task:
        for g in mine:
            if pending[g.id]:
                run_group(ctx, g, pending[g.id], task)
    results = store.write_results()
    cells_all = store.cells()
    return {
        "sweep": str(store.path),
        "results": str(results),
        "resumed": resumed,
        "shard": f"{shard[0]}/{shard[1]}" if shard else None,
        "cells_in_grid": sum(len(g.cells) for g in groups),
        "cells_in_shard": in_shard,
        "cells_computed": ctx.counters.get("cells_computed", 0),
        "cells_skipped": in_shard - todo,
        "cells_on_disk": len(cells_all),
        "groups": len(mine),
        "counters": {k: ctx.counters.get(k, 0) for k in
                     ("encoder_trainings", "embedding_passes", "reference_embedding_passes",
                      "bc_trainings", "bc_rep_head_trainings", "peer_trainings", "sim_evaluations",
                      "sim_reference_evaluations", "policy_exports")},
        "timings_s": {k: round(v, 3) for k, v in sorted(ctx.timings.items())},
        "wall_s": round(time.perf_counter() - t_start, 3),
        "sim": fields["sim"],
        "sizes": fields["sizes"],
    }
