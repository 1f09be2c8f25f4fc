"""``holodex train-policy --policy bc|bc-rep``: holodex's own baselines as a command of their own.

The same training as a sweep's BC and BC-Rep cells (``models.bc.train_bc``: an MLP head on a
ResNet trained end to end, or on a frozen SSL encoder's features, regressing s[t+k] - s[t]), on
the chosen episodes, with checkpoints in ``OUT.ckpt/`` that ``resume`` continues bit for bit, and
the result written as a policy bundle (``holodex sim eval`` / ``holodex act`` / ``serve`` load it
like VINN's). No lerobot needed.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.artifacts import atomic_directory, check_new_output
from holodex_cli.errors import InputError, UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)

BASELINES = ("bc", "bc-rep")
RESUME_FREE = ("resume", "overwrite", "checkpoint_every", "keep_checkpoints", "out", "device")


@dataclass
class BaselineConfig:
    dataset: str
    out: str
    policy: str = "bc"
    encoder: str | None = None  # bc-rep: the trained encoder whose frozen features the head reads
    episodes: list[int] | None = None  # None: every episode
    cameras: list[str] = field(default_factory=list)  # bc: empty = every camera; bc-rep: the encoder's
    bc: dict[str, Any] = field(default_factory=dict)  # models.bc.BCConfig's fields
    checkpoint_every: int = 100
    keep_checkpoints: bool = False
    resume: bool = False
    overwrite: bool = False

    def validate(self) -> "BaselineConfig":
        if self.policy not in BASELINES:
            raise UsageError(f"unknown baseline {self.policy!r}; choose one of {', '.join(BASELINES)}")
        if self.policy == "bc-rep" and not self.encoder:
            raise UsageError("bc-rep trains a head on a frozen encoder: give `encoder` (from train-encoder)")
        if self.policy == "bc" and self.encoder:
            raise UsageError("bc trains its own encoder end to end; `encoder` is for bc-rep")
        if self.checkpoint_every < 0:
            raise UsageError(f"`checkpoint_every` must be >= 0, got {self.checkpoint_every}")
        return self


def fingerprint(config: BaselineConfig) -> dict[str, Any]:
    d = dataclasses.asdict(config)
    for k in RESUME_FREE:
        d.pop(k, None)
    return d


def train_baseline(config: BaselineConfig, progress: ProgressFactory = null_progress,
                   command: str | None = None) -> dict[str, Any]:
    from holodex_cli.artifacts import provenance
    from holodex_cli.bundle.bc import write_bc_bundle
    from holodex_cli.models.bc import BCConfig, bc_data, train_bc
    from holodex_cli.models.checkpoint import (checkpoint_dir, resume_from, rng_state, save_checkpoint,
                                               set_rng_state)
    from holodex_cli.models.encoder_store import camera_preprocess_from_dataset, load_encoder

    config.validate()
    try:
        bc_cfg = BCConfig(**config.bc).validate()
    except TypeError as e:
        raise UsageError(f"unknown BC setting: {e}") from None
    ds = Dataset.open(config.dataset)
    inputs = [config.dataset] + ([config.encoder] if config.encoder else [])
    out = check_new_output(config.out, config.overwrite, inputs=inputs)
    encoder = spec = None
    if config.policy == "bc-rep":
        encoder, spec, _ = load_encoder(config.encoder)
        cameras = list(spec.cameras)
        if config.cameras and list(config.cameras) != cameras:
            raise UsageError(f"bc-rep reads the encoder's cameras ({', '.join(cameras)}); drop `cameras`")
    else:
        cameras = list(config.cameras) or ds.cameras
    for cam in cameras:
        ds.camera(cam)  # a UsageError naming the dataset's cameras
    known = [e.index for e in ds.episodes]
    episodes = known if config.episodes is None else list(config.episodes)
    missing = sorted(set(episodes) - set(known))
    if missing or not episodes:
        raise UsageError(f"`episodes` {missing or '(none)'} are not in the dataset (it has "
                         f"{len(known)})", path=ds.path)
    rows = ds.rows(episodes)
    data = bc_data(ds, rows, cameras)
    ckpt_dir = checkpoint_dir(out)
    if ckpt_dir.exists() and not config.resume:
        shutil.rmtree(ckpt_dir)
    resume = None
    found = resume_from(ckpt_dir, fingerprint(config)) if config.resume else None
    if found is not None:
        set_rng_state(found["rng"])
        resume = found["state"]
        log.info("resumed from %s (step %d)", found["path"], int(resume["step"]))

    def keep(step: int, state: dict[str, Any]) -> None:
        save_checkpoint(ckpt_dir, step, {"config": fingerprint(config), "state": state, "rng": rng_state()})

    try:
        model = train_bc(data, bc_cfg, encoder=encoder, encoder_spec=spec, progress=progress,
                         description=f"train {config.policy}", checkpoint=keep,
                         checkpoint_every=config.checkpoint_every, resume=resume)
    except (RuntimeError, KeyError, ValueError) as e:
        if resume is None:
            raise
        raise InputError(f"checkpoint does not fit this model: {str(e).splitlines()[0]}",
                         path=ckpt_dir) from None
    source = provenance(command, {"dataset": ds.path, **({"encoder": config.encoder} if config.encoder else {})})
    source["dataset"] = {"path": str(Path(ds.path).resolve())}
    source["config"] = dataclasses.asdict(config)
    with atomic_directory(out, config.overwrite, inputs=inputs) as tmp:
        write_bc_bundle(tmp, model, camera_preprocess=camera_preprocess_from_dataset(ds, cameras),
                        joint_names=list(ds.joint_names), rate_hz=float(ds.hz),
                        k_ahead=int(ds.skip), source=source)
    if not config.keep_checkpoints:
        shutil.rmtree(ckpt_dir, ignore_errors=True)
    losses = [c["loss"] for c in model.curve]
    return {"out": str(out), "policy": config.policy, "steps": len(model.curve),
            "final_loss": float(losses[-1]) if losses else float("nan"),
            "frames": int(len(rows)), "episodes": len(episodes), "cameras": cameras,
            "train_seconds": round(float(model.curve[-1]["time_s"]), 2) if model.curve else 0.0,
            "loss_mean_last_10": float(np.mean(losses[-10:])) if losses else float("nan")}
