"""Train LeRobot's ACT or Diffusion Policy on a holodex dataset (``holodex train-policy``).

The dataset goes through holodex's LeRobot v3 export (PNG frames in the parquet, resized to the
policy's image size; ``action`` the commanded target or the next state, absolute) into
``OUT.ckpt/lerobot/``, which lerobot's ``LeRobotDataset`` then serves with the action chunks
(``delta_timestamps``) each policy asks for. The model, its normalisation (pre/post-processors
built from the export's statistics) and its optimiser preset are lerobot's; the loop is ours:
one seeded random draw of frames per step (diffusion skips the last frames of each episode as
lerobot's sampler does), gradient clipping at the preset's norm, checkpoints in ``OUT.ckpt/``
that ``resume`` continues bit for bit on a CPU, and the output written atomically. Nothing
reaches the hub: ``push_to_hub`` is off and no pretrained backbone is fetched.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.artefact_kinds import PEER_POLICY
from holodex_cli.artifacts import atomic_directory, check_new_output, provenance
from holodex_cli.errors import InputError, TrainingError, UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.io.lerobot import EXTRA, IMAGE_PREFIX, REPO_ID, lerobot_scratch
from holodex_cli.io.lerobot_export import export_lerobot, resolve_action
from holodex_cli.peers.config import (ACT_MODELS, DIFFUSION_MODELS, MAX_IMAGE_SIZE, PeerConfig,
                                      fingerprint)
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)

HOLODEX_META = "holodex.json"  # beside lerobot's files: what the sim and holodex need to run it


@dataclass
class PeerResult:
    out: Path
    config: PeerConfig
    steps: int
    final_loss: float
    train_seconds: float
    parameters: int
    curve: list[dict[str, float]] = field(default_factory=list)


def import_lerobot_policies() -> Any:
    """lerobot's policy factory, offline; UsageError naming the extra when it is missing."""
    import os

    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ["HF_DATASETS_OFFLINE"] = "1"
    try:
        from lerobot.policies import factory
    except ImportError as e:
        raise UsageError(f"ACT and Diffusion Policy come from the optional lerobot package: {EXTRA} "
                         f"(in a venv of its own: lerobot 0.4 pins torch < 2.11; {e})") from None
    return factory


def resolve_image_size(config: PeerConfig, ds: Dataset) -> int:
    if config.image_size is not None:
        return int(config.image_size)
    stored = max(max(ds.image_shape(c)[:2]) for c in ds.cameras)
    return int(min(stored, MAX_IMAGE_SIZE))


def policy_config(config: PeerConfig, image_size: int, device: str) -> Any:
    """lerobot's ACTConfig / DiffusionConfig for ``config`` (features come from the dataset)."""
    lr = config.resolved_lr()
    steps = config.resolved_action_steps()
    if config.policy == "act":
        from lerobot.policies.act.configuration_act import ACTConfig

        return ACTConfig(device=device, push_to_hub=False, pretrained_backbone_weights=None,
                         chunk_size=config.chunk_size, n_action_steps=steps, optimizer_lr=lr,
                         optimizer_lr_backbone=lr, **ACT_MODELS[config.model])
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    crop = max(16, int(round(0.9 * image_size)))  # lerobot's default crops 84 of 96 px, at random
    return DiffusionConfig(device=device, push_to_hub=False, pretrained_backbone_weights=None,
                           horizon=config.horizon, n_obs_steps=config.n_obs_steps,
                           n_action_steps=steps, crop_shape=(crop, crop),
                           drop_n_last_frames=config.horizon - steps - config.n_obs_steps + 1,
                           noise_scheduler_type="DDIM", num_inference_steps=config.inference_steps,
                           optimizer_lr=lr, **DIFFUSION_MODELS[config.model])


def _training_rows(lds: Any, drop_last: int) -> np.ndarray:
    """Frame indices a step may draw: every frame, less the last ``drop_last`` of each episode."""
    eps = lds.meta.episodes
    rows = [np.arange(int(a), int(b) - max(0, drop_last))
            for a, b in zip(eps["dataset_from_index"], eps["dataset_to_index"])]
    rows = [r for r in rows if len(r)]
    if not rows:
        raise UsageError("every episode is shorter than the policy's horizon; lower `horizon`")
    return np.concatenate(rows)


def train_peer(config: PeerConfig, progress: ProgressFactory = null_progress,
               command: str | None = None) -> PeerResult:
    import torch
    from torch.utils.data import default_collate

    from holodex_cli.models.checkpoint import (checkpoint_dir, resume_from, rng_state,
                                               save_checkpoint, set_rng_state)
    from holodex_cli.models.device import resolve_device
    from holodex_cli.models.train_log import LOG_DIR, TrainLog
    from holodex_cli.threads import set_threads

    config.validate()
    factory = import_lerobot_policies()
    from lerobot.datasets.factory import resolve_delta_timestamps

    ds = Dataset.open(config.dataset)
    out = check_new_output(config.out, config.overwrite, inputs=[config.dataset])
    action = resolve_action(config.action, ds)
    size = resolve_image_size(config, ds)
    device = resolve_device(config.device)
    set_threads(config.num_threads)
    torch.manual_seed(config.seed)
    ckpt_dir = checkpoint_dir(out)
    if ckpt_dir.exists() and not config.resume:
        shutil.rmtree(ckpt_dir)  # a run that was not asked to continue starts afresh
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    export_dir = ckpt_dir / "lerobot"
    if not (export_dir / "meta" / "info.json").is_file():
        export_lerobot(ds.path, export_dir, video=False, action=action, image_size=size,
                       episodes=config.episodes, overwrite=True, progress=progress)
    with lerobot_scratch(ckpt_dir) as lrd:
        meta = lrd.LeRobotDatasetMetadata(REPO_ID, root=export_dir)
        try:
            pcfg = policy_config(config, size, device.type)
        except (ValueError, NotImplementedError) as e:  # lerobot's own checks of the settings
            raise UsageError(f"lerobot refused the {config.policy} settings: {str(e).splitlines()[0]}") from None
        policy = factory.make_policy(pcfg, ds_meta=meta)
        pre, post = factory.make_pre_post_processors(pcfg, dataset_stats=meta.stats)
        lds = lrd.LeRobotDataset(REPO_ID, root=export_dir,
                                 delta_timestamps=resolve_delta_timestamps(pcfg, meta))
        rows = _training_rows(lds, getattr(pcfg, "drop_n_last_frames", 0))  # diffusion's; ACT has none
        optimizer = pcfg.get_optimizer_preset().build(policy.get_optim_params())
        sched_cfg = pcfg.get_scheduler_preset()
        scheduler = sched_cfg.build(optimizer, config.steps) if sched_cfg is not None else None
        clip = float(pcfg.get_optimizer_preset().grad_clip_norm)
        gen = torch.Generator().manual_seed(config.seed)
        start, curve, elapsed = 0, [], 0.0
        found = resume_from(ckpt_dir, fingerprint(config)) if config.resume else None
        if found is not None:
            try:
                policy.load_state_dict(found["policy"])
                optimizer.load_state_dict(found["optimizer"])
                if scheduler is not None:
                    scheduler.load_state_dict(found["scheduler"])
            except (RuntimeError, ValueError, KeyError) as e:
                raise InputError(f"checkpoint does not fit this model: {str(e).splitlines()[0]}",
                                 path=found["path"]) from None
            gen.set_state(found["generator"])
            set_rng_state(found["rng"])
            start, curve = int(found["step"]), list(found["curve"])
            elapsed = float(found["train_seconds"])
            log.info("resumed from %s (step %d)", found["path"], start)
        n_params = sum(p.numel() for p in policy.parameters())
        log.info("%s (%s, %.1fM parameters): %d frames of %d episodes at %d px, action %s, %d steps",
                 config.policy, config.model, n_params / 1e6, len(lds), meta.total_episodes, size,
                 action, config.steps)
        policy.train()
        events = TrainLog(ckpt_dir / LOG_DIR if config.tensorboard else None)
        t0, loss_acc, n_acc, last = time.perf_counter(), 0.0, 0, float("nan")
        with progress(f"train {config.policy}", total=config.steps, unit="step") as bar:
            bar.advance(start)
            for step in range(start, config.steps):
                pick = rows[torch.randint(len(rows), (config.batch_size,), generator=gen).numpy()]
                batch = pre(default_collate([lds[int(i)] for i in pick]))
                loss, _ = policy.forward(batch)
                if not torch.isfinite(loss):
                    raise TrainingError(f"{config.policy} loss became {float(loss)} at step {step}; "
                                        f"lower `lr` (now {config.resolved_lr()})")
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), clip)
                optimizer.step()
                optimizer.zero_grad(set_to_none=True)
                if scheduler is not None:
                    scheduler.step()
                last = float(loss.detach())
                loss_acc, n_acc = loss_acc + last, n_acc + 1
                done = step + 1
                if done % config.log_every == 0 or done == config.steps:
                    curve.append({"step": done, "loss": loss_acc / n_acc,
                                  "lr": optimizer.param_groups[0]["lr"]})
                    events.scalars(done, "train", **{k: curve[-1][k] for k in ("loss", "lr")})
                    loss_acc, n_acc = 0.0, 0
                bar.advance(1, loss=last)
                if config.checkpoint_every and done % config.checkpoint_every == 0 and done < config.steps:
                    save_checkpoint(ckpt_dir, done, {
                        "config": fingerprint(config), "policy": policy.state_dict(),
                        "optimizer": optimizer.state_dict(),
                        "scheduler": scheduler.state_dict() if scheduler is not None else {},
                        "generator": gen.get_state(), "rng": rng_state(), "curve": curve,
                        "train_seconds": elapsed + time.perf_counter() - t0})
        elapsed += time.perf_counter() - t0
        policy.eval()
        resolved = replace(config, image_size=size, action=action, device=device.type,
                           n_action_steps=config.resolved_action_steps(), lr=config.resolved_lr())
        stored = {c: list(ds.image_shape(c)[:2]) for c in ds.cameras}
        with atomic_directory(out, config.overwrite, inputs=[config.dataset]) as tmp:
            events.copy_into(tmp)
            policy.save_pretrained(tmp)
            pre.save_pretrained(tmp)
            post.save_pretrained(tmp)
            meta_out = {
                "policy": config.policy, "lerobot_type": pcfg.type,
                "cameras": list(ds.cameras), "camera_shapes": stored, "image_size": size,
                "joint_names": list(ds.joint_names), "rate_hz": float(ds.hz),
                "action": action,
                "action_doc": {"command": "absolute joint target: the commanded target of the next frame",
                               "next": "absolute joint target: the next frame's measured state"}[action],
                "state_key": "observation.state", "image_keys": {c: IMAGE_PREFIX + c for c in ds.cameras},
            }
            (tmp / HOLODEX_META).write_text(json.dumps(meta_out, indent=1))
            PEER_POLICY.write_manifest(
                tmp, **meta_out, config=asdict(resolved), steps=config.steps,
                final_loss=last, train_seconds=round(elapsed, 2), parameters=int(n_params),
                curve=curve, lerobot_version=_lerobot_version(),
                source=provenance(command, {"dataset": ds.path}))
    if not config.keep_checkpoints:
        shutil.rmtree(ckpt_dir, ignore_errors=True)
    return PeerResult(out=out, config=resolved, steps=config.steps, final_loss=last,
                      train_seconds=round(elapsed, 2), parameters=int(n_params), curve=curve)


def _lerobot_version() -> str:
    try:
        from importlib.metadata import version

        return version("lerobot")
    except Exception:  # noqa: BLE001
        return "?"
