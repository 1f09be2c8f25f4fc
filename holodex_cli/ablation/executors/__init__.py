"""Where a sweep runs: in this process (``local``), or as N jobs, job i running shard i/N into
the same sweep directory, on SLURM through submitit or on Ray (``holodex ablate --executor``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from holodex_cli.ablation.config import SweepConfig
from holodex_cli.ablation.executors.base import JobsFailed, run_distributed
from holodex_cli.ablation.executors.settings import EXECUTORS, ExecutorConfig
from holodex_cli.errors import UsageError
from holodex_cli.progress import ProgressFactory, null_progress

__all__ = ["EXECUTORS", "ExecutorConfig", "JobsFailed", "run_ablation", "run_distributed"]


def run_ablation(dataset_path: str | Path, out: str | Path, config: SweepConfig,
                 executor: ExecutorConfig | None = None, *, shard: tuple[int, int] | None = None,
                 overwrite: bool = False, progress: ProgressFactory = null_progress,
                 command: str | None = None) -> dict[str, Any]:
    """The sweep (or, locally, one ``shard``) on ``executor`` (default: this process)."""
    executor = (executor or ExecutorConfig()).validate(device=config.device)
    if not executor.distributed:
        from holodex_cli.ablation.executors.local import run_local

        return run_local(dataset_path, out, config, shard=shard, overwrite=overwrite,
                         progress=progress, command=command)
    if shard is not None:
        raise UsageError(f"`shard` runs one slice in this process; `executor` {executor.executor} "
                         f"slices the sweep itself (into `jobs` jobs): give one or the other")
    return run_distributed(dataset_path, out, config, executor, overwrite=overwrite,
                           progress=progress, command=command)
