"""The sweep's integration points with the other stages, one small function each.

train-encoder (issue 4), frame embedding (build-index), the policy runtime (export) and the sim
(closed-loop scoring) are called only from here, so a change in one of them touches one
function.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from holodex_cli.errors import UsageError
from holodex_cli.extras import install_hint
from holodex_cli.models.encoder_store import (EncoderSpec, camera_preprocess_from_dataset,
                                              load_encoder)
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)


# -- encoders ------------------------------------------------------------------------------------
class _DropMessage(logging.Filter):
    def __init__(self, text: str):
        super().__init__()
        self.text = text

    def filter(self, record: logging.LogRecord) -> bool:
        return self.text not in record.getMessage()


def train_encoder(dataset_path: Path, algo: str, seed: int, episodes: Sequence[int],
                  cameras: Sequence[str], config: Any, out: Path,
                  progress: ProgressFactory = null_progress) -> None:
    """Train ``algo`` on ``episodes`` only (never the held-out ones) into encoder dir ``out``.

    No per-epoch validation (the sweep scores every encoder itself); a checkpoint left by a
    killed sweep is resumed.
    """
    from holodex_cli.models import trainer
    from holodex_cli.models.checkpoint import checkpoint_dir
    from holodex_cli.models.train_config import TrainConfig

    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    fixed = {"dataset", "out", "algo", "cameras", "episodes", "val_episodes", "seed", "resume",
             "overwrite", "method_options"}
    bad = sorted(k for k in config.encoder_options if k not in fields or k in fixed)
    if bad:
        raise UsageError(f"encoder option(s) {', '.join(bad)} cannot be set for the sweep; "
                         f"settable: {', '.join(sorted(fields - fixed))}")
    steps = None if config.encoder_epochs is not None else config.encoder_steps
    options: dict[str, Any] = {
        "backbone": config.backbone, "image_size": config.image_size,
        "batch_size": config.encoder_batch_size, "device": config.device,
        "steps": steps, "epochs": None if config.encoder_epochs is None else int(config.encoder_epochs),
        "val_every": 0,
        "log_every": max(1, min(10, (steps or 200) // 20)),
        **config.encoder_options,
        "method_options": dict(config.method_options.get(algo, {})),
    }
    cfg = TrainConfig(dataset=str(dataset_path), out=str(out), algo=algo, cameras=list(cameras),
                      episodes=list(episodes), val_episodes=[], seed=int(seed),
                      resume=checkpoint_dir(out).is_dir(), overwrite=out.exists(), **options)
    quiet = _DropMessage("training without validation")  # the sweep validates by itself
    log_ = logging.getLogger(trainer.__name__)
    log_.addFilter(quiet)
    try:
        trainer.train_encoder(cfg, progress=progress)
    finally:
        log_.removeFilter(quiet)


def load_trained_encoder(path: Path) -> tuple[torch.nn.Module, EncoderSpec, dict[str, Any]]:
    return load_encoder(path)


def encoder_curve(path: Path) -> Any:
    """The training curve an encoder directory stores (curve.json), or None."""
    p = Path(path) / "curve.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def random_encoder(arch: str, image_size: int, cameras: list[str], dataset: Any, seed: int,
                   mean: list[float], std: list[float],
                   input_stage: str = "rgb") -> tuple[torch.nn.Module, EncoderSpec]:
    """A randomly initialised backbone (the reference every trained encoder must beat): the
    initialisation ``train-encoder --algo random --seed`` saves (the same function), with the
    sweep's input stage so that the floor sees what the trained encoders see."""
    from holodex_cli.models.ssl.random_init import random_init_backbone

    backbone = random_init_backbone(arch, seed, input_stage).eval()
    spec = EncoderSpec(arch=arch, image_size=image_size, feature_dim=int(backbone.feature_dim),
                       cameras=list(cameras), mean=list(mean), std=list(std), algo="random",
                       input_stage=input_stage,
                       camera_preprocess=camera_preprocess_from_dataset(dataset, list(cameras)))
    return backbone, spec


def save_random_encoder(out: Path, backbone: torch.nn.Module, spec: EncoderSpec, seed: int,
                        dataset_path: Path, episodes: Sequence[int]) -> None:
    """The reference group's random-init encoder as an encoder directory (``algos`` random)."""
    from holodex_cli.models.ssl.random_init import save_untrained

    save_untrained(out, backbone, spec, seed=seed, dataset=dataset_path, episodes=list(episodes),
                   normalisation="channel_stats over a sample of the training episodes' frames "
                                 "(the sweep's reference group)")


def embed_rows(backbone: torch.nn.Module, spec: EncoderSpec, dataset: Any, cameras: list[str],
               device: str = "cpu", progress: ProgressFactory = null_progress) -> np.ndarray:
    """One embedding per dataset row (cameras concatenated), exactly as build-index embeds."""
    from holodex_cli.knn.embedding import embed_dataset

    return embed_dataset(backbone.to(device), spec, dataset, cameras, dataset.rows(),
                         device=device, progress=progress)


# -- policy bundles (what the sim scores: the artefact a robot would load) -------------------------
def write_vinn_policy(directory: Path, backbone: torch.nn.Module, spec: EncoderSpec, dataset: Any,
                      cameras: list[str], rows: np.ndarray, embeddings: np.ndarray, *, k: int,
                      weighting: str, temperature: float, mode: str, source: dict[str, Any],
                      buffer: int | None = None, min_step: float | None = None,
                      target: str | None = None) -> None:
    """A VINN bundle over ``rows`` (whole episodes) into ``directory`` (made atomic by the caller)."""
    from holodex_cli.bundle.vinn import write_vinn_bundle
    from holodex_cli.vinn_core.faiss_index import make_faiss_index
    from holodex_cli.vinn_core.retrieval import VinnOptions
    from holodex_cli.vinn_core.tables import frame_tables

    tables = frame_tables(dataset, rows)
    options = VinnOptions(k=int(k), weighting=weighting, temperature=float(temperature), mode=mode,
                          buffer=VinnOptions.buffer if buffer is None else int(buffer),
                          min_step=VinnOptions.min_step if min_step is None else float(min_step),
                          target=VinnOptions.target if target is None else target,
                          k_ahead=int(dataset.skip)).validate()
    write_vinn_bundle(directory, backbone=backbone, spec=spec, cameras=list(cameras),
                      camera_preprocess=camera_preprocess_from_dataset(dataset, list(cameras)),
                      faiss_index=make_faiss_index(embeddings, "flat"), tables=tables,
                      options=options, joint_names=list(dataset.joint_names),
                      rate_hz=float(dataset.hz), source=source)


def write_bc_policy(directory: Path, model: Any, dataset: Any, source: dict[str, Any]) -> None:
    """A BC / BC-Rep bundle into ``directory`` (made atomic by the caller)."""
    from holodex_cli.bundle.bc import write_bc_bundle

    write_bc_bundle(directory, model,
                    camera_preprocess=camera_preprocess_from_dataset(dataset, model.cameras),
                    joint_names=list(dataset.joint_names), rate_hz=float(dataset.hz),
                    k_ahead=int(dataset.skip), source=source)


def load_policy(path: Path) -> Any:
    """The runtime's policy for a bundle (VINN or BC), exactly as ``holodex act`` loads it."""
    from holodex_cli.runtime import Policy

    return Policy.load(path)


# -- sim -------------------------------------------------------------------------------------------
def sim_unavailable_reason() -> str | None:
    """None when closed-loop scoring can run here (MuJoCo and a headless GL backend), else why."""
    try:
        from holodex_cli.sim.gl import import_mujoco

        import_mujoco()  # picks a working headless backend before mujoco is imported
        from holodex_cli.sim import evaluate  # noqa: F401
    except ImportError as e:
        return f"the sim extra is not importable ({e}); {install_hint('sim')}"
    except UsageError as e:
        return str(e)
    return None


def dataset_sim_task(dataset: Any) -> str | None:
    """The sim task a dataset was recorded from (episode metadata ``holodex.sim.task``)."""
    from holodex_cli.sim.privileged import recorded_tasks  # numpy and json only: no mujoco

    tasks = recorded_tasks(dataset)
    if len(tasks) > 1:
        log.warning("dataset mixes sim tasks %s; pass `sim_task`", sorted(tasks))
        return None
    return next(iter(tasks), None)


def check_sim_task(task: str, cameras: Sequence[str], joint_names: Sequence[str]) -> None:
    """Fail before any training when the sim cannot score this dataset's policies."""
    from holodex_cli.sim.hand_mjcf import JOINT_NAMES
    from holodex_cli.sim.scene import CAMERAS
    from holodex_cli.sim.tasks import get_task

    get_task(task)  # UsageError naming the known tasks
    foreign = [c for c in cameras if c not in CAMERAS]
    if foreign:
        raise UsageError(f"`sim_task` {task}: the policies would use camera(s) {', '.join(foreign)}, "
                         f"the sim renders {', '.join(CAMERAS)}; choose `camera` or `sim_episodes` 0")
    if sorted(joint_names) != sorted(JOINT_NAMES):
        raise UsageError(f"`sim_task` {task}: the dataset's {len(joint_names)} joints are not the "
                         f"sim hand's {len(JOINT_NAMES)} ({JOINT_NAMES[0]} .. {JOINT_NAMES[-1]}); "
                         f"use `sim_episodes` 0")


def sim_reference(cell_policy: str, dataset_path: Any) -> Any:
    """The sim reference of a reference cell: teacher, random actions, or (from the dataset's
    demos) blind replay and state-only nearest neighbour."""
    from holodex_cli.sim.references import reference_policy

    if cell_policy in ("teacher", "random-policy"):
        return reference_policy("teacher" if cell_policy == "teacher" else "random")
    return reference_policy(cell_policy, demos=str(dataset_path))


def sim_evaluate(policy: Any, task: str, episodes: int, seed: int, objects: str,
                 progress: ProgressFactory = null_progress, control: str = "ramp") -> dict[str, Any]:
    """Closed-loop success of ``policy`` (a PolicyLike, or the sim's "teacher" / "random") on
    ``objects`` ("train" or "unseen"); ``control`` is the sweep's ``sim_control`` (ramp | step)."""
    from holodex_cli.sim.evaluate import evaluate

    r = evaluate(policy, task, episodes=episodes, seed=seed, objects=objects, progress=progress,
                 ramp=control == "ramp")
    return {"objects": objects, "episodes": int(r.episodes), "successes": int(r.successes),
            "retrieval": r.retrieval,
            "rate": float(r.success_rate), "ci95": [float(v) for v in r.ci95],
            "time_to_success_s": r.time_to_success_s, "failures": dict(r.failures),
            "outcomes": [{"episode": o.episode, "object": o.object, "success": bool(o.success),
                          "time_to_success_s": o.time_to_success_s, "progress": o.progress,
                          "failure": o.failure}
                         for o in r.outcomes]}
