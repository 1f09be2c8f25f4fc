"""The ``local`` executor: the whole sweep (or one ``shard``) in this process, as before."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from holodex_cli.ablation.config import SweepConfig
from holodex_cli.ablation.executors.settings import ExecutorConfig
from holodex_cli.ablation.runner import run_sweep
from holodex_cli.artifacts import MANIFEST, write_json
from holodex_cli.manifests import load_manifest
from holodex_cli.progress import ProgressFactory, null_progress


def run_local(dataset_path: str | Path, out: str | Path, config: SweepConfig, *,
              shard: tuple[int, int] | None = None, overwrite: bool = False,
              progress: ProgressFactory = null_progress, command: str | None = None
              ) -> dict[str, Any]:
    """``run_sweep``; a sweep that another executor ran before now records this one (a local run
    of a sweep no executor ran leaves its manifest as it always was)."""
    summary = run_sweep(dataset_path, out, config, shard=shard, overwrite=overwrite,
                        progress=progress, command=command)
    record_executor(Path(out), ExecutorConfig())
    return summary


def record_executor(out: Path, executor: ExecutorConfig) -> None:
    manifest = load_manifest(out, "sweep")
    if "executor" in manifest and manifest["executor"] != executor.record():
        manifest["executor"] = executor.record()
        write_json(out / MANIFEST, manifest)
