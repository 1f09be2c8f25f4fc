"""The encoder training loop: one SSL method, batched on-device augmentation, checkpoints, DDP.

Per step: take this rank's slice of the epoch's global permutation (all ranks share it, so the
sharding is DistributedSampler-like), index the uint8 frame tensor, draw two augmented views
with a generator seeded from (seed, rank, step), run the method under autocast, step the
optimiser, update momentum targets. Everything random is a function of the seed and the step,
so ``--resume`` from a checkpoint reproduces an uninterrupted run exactly (CPU, fixed threads).

Checkpoints go to ``OUT.ckpt/`` beside the output (removed after success unless
``keep_checkpoints``). Only rank 0 validates, checkpoints and writes the encoder.

``algo`` "random" runs no loop: :func:`write_untrained` validates the seeded initial backbone
once and writes it like a trained encoder (the floor that SSL must beat).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
import numpy as np
import torch

from holodex_cli.artifacts import refuse_output_over_inputs
from holodex_cli.errors import InputError, TrainingError, UsageError
from holodex_cli.models import distributed
from holodex_cli.models.augment import BatchAugment
from holodex_cli.models.backbones import load_pretrained
from holodex_cli.models.checkpoint import (checkpoint_dir, resume_from, rng_state,
                                           save_checkpoint, set_rng_state)
from holodex_cli.models.embed import autocast_dtype
from holodex_cli.models.encoder_store import EncoderSpec
from holodex_cli.models.optim import build_optimizer, lr_at
from holodex_cli.models.ssl import RANDOM, SSLMethod, build_method
from holodex_cli.models.ssl.random_init import random_init_backbone
from holodex_cli.models.device import resolve_device
from holodex_cli.models.train_config import TrainConfig, fingerprint
from holodex_cli.models.train_log import LOG_DIR, TrainLog
from holodex_cli.models.train_output import write_encoder
from holodex_cli.models.train_setup import Prepared, prepare
from holodex_cli.models.validation import MEASURE, Validation, Validator
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.threads import set_threads

log = logging.getLogger(__name__)


@dataclass
class TrainResult:
    out: Path | None  # None on ranks other than 0
    spec: EncoderSpec
    config: TrainConfig
    steps: int
    final_loss: float | None  # None: the untrained encoder (algo "random") has no loss
    images_per_s: float | None
    validation: dict | None  # the last validation (with the untrained baseline beside it)
    method: SSLMethod | None = field(repr=False)  # None for algo "random"
    backbone: torch.nn.Module | None = field(default=None, repr=False)  # the saved encoder


def validation_record(res: Validation, step: int, epoch: float, k: int, baseline: dict) -> dict:
    """One row of the per-epoch validation (curve.json's ``validation``, the manifest's last)."""
    record = {"step": step, "epoch": epoch, "k": k,
              "mse_at_k": res.at(k), "baseline_mse_at_k": baseline["mse_at_k"],
              "mean_action_mse": res.mean_action_mse, "mse": res.report.mse,
              "ks": res.report.ks, "mode": res.report.mode, "measure": MEASURE}
    if res.deployed is not None:
        record["deployed_rule"] = {"mode": res.deployed.mode, "mse_at_k": res.deployed.at(k),
                                   "mse": res.deployed.mse}
    return record


def baseline_record(res: Validation, k: int, pretrained: bool) -> dict:
    """The untrained (or pretrained) starting encoder's validation, beside every later one."""
    return {"encoder": "pretrained" if pretrained else "random-init", "k": k,
            "mse_at_k": res.at(k), **res.to_dict()}


def make_validator(p: Prepared) -> Validator | None:
    c = p.config
    if p.val_frames is None:
        log.info("no held-out episodes: training without validation")
        return None
    return Validator(p.dataset, len(c.cameras), p.train_rows, p.val_rows, p.frames,
                     p.val_frames, ks=list(range(1, c.val_k_max + 1)),
                     weighting=c.val_weighting, temperature=c.val_temperature, mode=c.val_mode,
                     threads=torch.get_num_threads())


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1, np.uint64)[0] >> 1)


def epoch_permutation(seed: int, epoch: int, n: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(_seed(seed, 0, epoch))
    return torch.randperm(n, generator=g)


def build_model(p: Prepared, device: torch.device) -> SSLMethod:
    c = p.config
    backbone = random_init_backbone(c.backbone, c.seed, c.input_stage)  # algo "random" saves exactly this
    if c.pretrained:
        load_pretrained(backbone, c.pretrained)
    method = build_method(c.algo, backbone, c.method_options).to(device)
    if c.channels_last:
        method = method.to(memory_format=torch.channels_last)
    p.spec.feature_dim = int(backbone.feature_dim)
    return method


class _Run:
    def __init__(self, config: TrainConfig, device: torch.device, ctx: distributed.DistContext,
                 progress: ProgressFactory, command: str | None):
        self.ctx, self.device, self.command = ctx, device, command
        self.progress = progress if ctx.is_main else null_progress
        set_threads(config.num_threads, processes=ctx.world_size)
        self.p = prepare(config, device, ctx.world_size, self.progress, load_validation=ctx.is_main)
        self.c = c = self.p.config
        self.method = build_model(self.p, device)
        self.optimizer = build_optimizer(c.optimizer, self.method, c.lr, c.weight_decay)
        self.scaler = (torch.amp.GradScaler("cuda") if c.precision == "fp16" and device.type == "cuda"
                       else None)
        self.augment = BatchAugment(c.augment, self.p.spec.mean, self.p.spec.std, c.image_size)
        self.ckpt_dir = checkpoint_dir(c.out)
        self.start_step = 0
        self.curve: list[dict] = []
        self.validations: list[dict] = []
        self.baseline: dict | None = None
        self.acc = {"loss": 0.0, "n": 0}
        self.last_ckpt: str | None = None
        self.last_loss = float("nan")
        self.validator = self._validator()
        if c.resume:
            self._resume()
        if c.tensorboard and ctx.is_main and not c.resume:  # a fresh run: no earlier run's events
            shutil.rmtree(self.ckpt_dir / LOG_DIR, ignore_errors=True)
        self.events = TrainLog(self.ckpt_dir / LOG_DIR if c.tensorboard and ctx.is_main else None)
        self.model = self.method
        if ctx.enabled:
            self.model = torch.nn.parallel.DistributedDataParallel(
                self.method, device_ids=[device.index] if device.type == "cuda" else None)

    # -- setup -----------------------------------------------------------------------------
    def _validator(self) -> Validator | None:
        return make_validator(self.p) if self.ctx.is_main else None

    def _resume(self) -> None:
        ckpt = resume_from(self.ckpt_dir, fingerprint(self.c))
        if ckpt is None:
            return
        if ckpt["world_size"] != self.ctx.world_size:
            raise UsageError(f"`resume`: the checkpoint was made with {ckpt['world_size']} "
                             f"process(es), this run has {self.ctx.world_size}", path=ckpt["path"])
        try:
            self.method.load_state_dict(ckpt["method"])
            self.optimizer.load_state_dict(ckpt["optimizer"])
        except (RuntimeError, ValueError, KeyError) as e:
            raise InputError(f"checkpoint does not fit this model: {str(e).splitlines()[0]}",
                             path=ckpt["path"]) from None
        if self.scaler is not None and ckpt.get("scaler"):
            self.scaler.load_state_dict(ckpt["scaler"])
        set_rng_state(ckpt["rng"])
        self.start_step = int(ckpt["step"])
        self.curve, self.validations = ckpt["curve"], ckpt["validations"]
        self.baseline, self.acc = ckpt["baseline"], ckpt["acc"]
        self.last_ckpt, self.last_loss = ckpt["path"], float(ckpt["last_loss"])
        if self.baseline is not None and self.baseline.get("measure") != MEASURE:
            log.warning("`resume`: the checkpoint's validation figures (and the untrained baseline) "
                        "were measured with the deployed rule s[t*+k]-s[t], not the report's "
                        "measure; figures from now on are the report's, on another scale")
        log.info("resumed from %s (step %d)", ckpt["path"], self.start_step)

    # -- pieces of a step --------------------------------------------------------------------
    def _batch(self, step: int, perm: torch.Tensor) -> torch.Tensor:
        b, gb = self.c.batch_size, self.c.batch_size * self.ctx.world_size
        j = step % self.p.steps_per_epoch
        idx = perm[j * gb + self.ctx.rank * b: j * gb + (self.ctx.rank + 1) * b]
        batch = self.p.frames.index_select(0, idx)
        return batch.to(self.device, non_blocking=True)

    def _views(self, batch: torch.Tensor, step: int) -> tuple[torch.Tensor, torch.Tensor]:
        gen = torch.Generator(device=self.device).manual_seed(_seed(self.c.seed, 1, self.ctx.rank, step))
        v1, v2 = self.augment(batch, gen), self.augment(batch, gen)
        if self.c.channels_last:
            v1 = v1.contiguous(memory_format=torch.channels_last)
            v2 = v2.contiguous(memory_format=torch.channels_last)
        return v1, v2

    def _check_finite(self, loss: torch.Tensor, step: int) -> float:
        value = float(distributed.all_reduce_mean(loss.detach().float()))
        if not math.isfinite(value):
            where = (f"the last good checkpoint is {self.last_ckpt}; `resume` continues from it "
                     "(lower `lr` first)") if self.last_ckpt else "no checkpoint was written yet"
            raise TrainingError(f"loss is {value} at step {step + 1}; training stopped, "
                                f"nothing was written to {self.c.out}; {where}")
        return value

    def _validate(self, step: int) -> None:
        if self.validator is None:
            return
        res = self.validator(self.method.backbone, self.p.spec, self.device, self.c.precision,
                             self.c.channels_last)
        k = self.c.val_k
        record = validation_record(res, step, step / self.p.steps_per_epoch, k, self.baseline)
        self.validations.append(record)
        self.events.scalars(step, "validation", held_out_mse=res.at(k),
                         untrained_encoder=self.baseline["mse_at_k"], mean_action=res.mean_action_mse)
        log.info("step %d: held-out action MSE (z-scored, as in the report) at k=%d: %.3f; "
                 "untrained encoder %.3f, mean-action predictor %.3f (lower is better)",
                 step, k, res.at(k), self.baseline["mse_at_k"], res.mean_action_mse)

    def _baseline(self) -> None:
        if self.validator is None or self.baseline is not None:
            return
        res = self.validator(self.method.backbone, self.p.spec, self.device, self.c.precision,
                             self.c.channels_last)
        self.baseline = baseline_record(res, self.c.val_k, bool(self.c.pretrained))

    def _checkpoint(self, steps_done: int) -> None:
        if not self.ctx.is_main:
            return
        payload = {"config": fingerprint(self.c), "world_size": self.ctx.world_size,
                   "method": self.method.state_dict(), "optimizer": self.optimizer.state_dict(),
                   "scaler": self.scaler.state_dict() if self.scaler else None, "rng": rng_state(),
                   "curve": self.curve, "validations": self.validations,
                   "baseline": self.baseline, "acc": dict(self.acc), "last_loss": self.last_loss}
        self.last_ckpt = str(save_checkpoint(self.ckpt_dir, steps_done, payload))

    # -- the loop ------------------------------------------------------------------------------
    def run(self) -> TrainResult:
        c, p = self.c, self.p
        total, spe = int(c.steps), p.steps_per_epoch
        gb = c.batch_size * self.ctx.world_size
        check_every = 1 if self.device.type == "cpu" else max(1, c.log_every)
        dtype = autocast_dtype(c.precision)
        self._baseline()
        self.method.train()
        perm, perm_epoch = None, -1
        t_log, n_log = time.perf_counter(), 0
        with self.progress(f"train {c.algo}", total=total * gb, unit="img") as task:
            task.advance(self.start_step * gb)
            for step in range(self.start_step, total):
                epoch = step // spe
                if epoch != perm_epoch:
                    perm = epoch_permutation(c.seed, epoch, p.num_samples).to(p.frames.device)
                    perm_epoch = epoch  # on the frames' device: slicing it needs no host sync
                v1, v2 = self._views(self._batch(step, perm), step)
                for group in self.optimizer.param_groups:
                    group["lr"] = lr_at(step, total, c.lr, c.warmup_steps, c.lr_schedule)
                with torch.autocast(self.device.type, dtype=dtype or torch.float32,
                                    enabled=dtype is not None):
                    loss = self.model(v1, v2)
                last = step == total - 1
                checkpoint_due = c.checkpoint_every and (step + 1) % c.checkpoint_every == 0
                if (step + 1) % check_every == 0 or last or checkpoint_due:
                    self.last_loss = self._check_finite(loss, step)
                    self.acc["loss"] += self.last_loss
                    self.acc["n"] += 1
                self.optimizer.zero_grad(set_to_none=True)
                if self.scaler is not None:
                    self.scaler.scale(loss).backward()
                    self.scaler.step(self.optimizer)
                    self.scaler.update()
                else:
                    loss.backward()
                    self.optimizer.step()
                self.method.on_step_end(step, total)
                n_log += gb
                epoch_end = (step + 1) % spe == 0
                val_due = last or bool(epoch_end and c.val_every and (epoch + 1) % c.val_every == 0)
                if (step + 1) % c.log_every == 0 or last or val_due:
                    now = time.perf_counter()
                    mean_loss = self.acc["loss"] / max(1, self.acc["n"])
                    rate = n_log / max(now - t_log, 1e-9)
                    self.curve.append({"step": step + 1, "epoch": round((step + 1) / spe, 4),
                                       "loss": mean_loss, "lr": self.optimizer.param_groups[0]["lr"],
                                       "images_per_s": round(rate, 2)})
                    self.events.scalars(step + 1, "train", **{k: self.curve[-1][k] for k in
                                                           ("loss", "lr", "images_per_s", "epoch")})
                    self.acc = {"loss": 0.0, "n": 0}
                    t_log, n_log = now, 0
                    task.advance(0, loss=float(mean_loss), epoch=f"{(step + 1) / spe:.2f}")
                t_aside = time.perf_counter()  # validation and checkpoints do not count in images/s
                if last:
                    distributed.average_buffers(self.method)  # one model on every rank
                if val_due:
                    self._validate(step + 1)
                if checkpoint_due and not last:
                    self._checkpoint(step + 1)
                t_log += time.perf_counter() - t_aside
                task.advance(gb)
        return self._finish(total, self.last_loss)

    def _finish(self, total: int, last_loss: float) -> TrainResult:
        c, p = self.c, self.p
        rates = [r["images_per_s"] for r in self.curve[1:]] or [r["images_per_s"] for r in self.curve]
        ips = float(np.median(rates)) if rates else 0.0
        last_val = self.validations[-1] if self.validations else None
        out = None
        if self.ctx.is_main:
            if c.keep_checkpoints:
                self._checkpoint(total)
            inputs = {"dataset": c.dataset, **({"pretrained": c.pretrained} if c.pretrained else {})}
            write_encoder(
                c.out, c.overwrite, self.method.backbone, p.spec, c,
                method={"name": c.algo, "options": self.method.resolved_options()},
                training={"steps": total, "steps_per_epoch": p.steps_per_epoch,
                          "world_size": self.ctx.world_size,
                          "global_batch_size": c.batch_size * self.ctx.world_size,
                          "num_samples": p.num_samples, "final_loss": last_loss,
                          "images_per_s": ips},
                validation={"last": last_val, "baseline": self.baseline},
                train_rows=self.curve, val_rows=self.validations, baseline=self.baseline,
                command=self.command, inputs=inputs, before_seal=self.events.copy_into)
            out = Path(c.out)
            if not c.keep_checkpoints:
                shutil.rmtree(self.ckpt_dir, ignore_errors=True)
        distributed.barrier()
        return TrainResult(out=out, spec=p.spec, config=c, steps=total, final_loss=last_loss,
                           images_per_s=ips, validation={"last": last_val, "baseline": self.baseline},
                           method=self.method, backbone=self.method.backbone)


def write_untrained(config: TrainConfig, device: torch.device,
                    progress: ProgressFactory = null_progress,
                    command: str | None = None) -> TrainResult:
    """``algo`` "random": the seeded initial backbone, validated once, written as an encoder.

    The same preparation as training (cameras, split, frames, normalisation from the training
    frames), no optimisation: seconds. Its one held-out validation is step 0 of curve.json and
    is its own "untrained encoder" baseline, so reports read it like a trained encoder's.
    """
    set_threads(config.num_threads)
    p = prepare(config, device, 1, progress)
    c = p.config
    backbone = random_init_backbone(c.backbone, c.seed, c.input_stage).to(device)
    if c.channels_last:
        backbone = backbone.to(memory_format=torch.channels_last)
    p.spec.feature_dim = int(backbone.feature_dim)
    validator = make_validator(p)
    baseline = last = None
    rows: list[dict] = []
    if validator is not None:
        res = validator(backbone, p.spec, device, c.precision, c.channels_last)
        baseline = baseline_record(res, c.val_k, pretrained=False)
        last = validation_record(res, 0, 0.0, c.val_k, baseline)
        rows = [last]
        log.info("untrained encoder: held-out action MSE (z-scored, as in the report) at k=%d: "
                 "%.3f, mean-action predictor %.3f (lower is better)", c.val_k, res.at(c.val_k),
                 res.mean_action_mse)
    validation = {"last": last, "baseline": baseline}
    write_encoder(
        c.out, c.overwrite, backbone, p.spec, c, method={"name": RANDOM, "options": {}},
        training={"steps": 0, "steps_per_epoch": 0, "world_size": 1, "global_batch_size": None,
                  "num_samples": p.num_samples, "final_loss": None, "images_per_s": None},
        validation=validation, train_rows=[{"step": 0, "epoch": 0.0}], val_rows=rows,
        baseline=baseline, command=command, inputs={"dataset": c.dataset})
    return TrainResult(out=Path(c.out), spec=p.spec, config=c, steps=0, final_loss=None,
                       images_per_s=None, validation=validation, method=None, backbone=backbone)


def train_encoder(config: TrainConfig, progress: ProgressFactory = null_progress,
                  command: str | None = None) -> TrainResult:
    """Train ``config.algo`` on the dataset's training episodes and write the encoder directory.

    Under torchrun (WORLD_SIZE > 1) every process calls this; rank 0 writes.
    """
    inputs = [config.dataset, config.pretrained]
    refuse_output_over_inputs(config.out, inputs)  # exit 3 before training, not after it
    refuse_output_over_inputs(checkpoint_dir(config.out), inputs,
                              option="`out`'s checkpoint directory")
    device = resolve_device(config.device)
    if config.algo == RANDOM:
        if int(os.environ.get("WORLD_SIZE", "1")) > 1 or distributed.is_distributed():
            raise UsageError("`algo` random trains nothing: run it in one process, not under "
                             "torchrun")
        return write_untrained(dataclasses.replace(config), device, progress, command)
    ctx = distributed.init_from_env(device.type)
    try:
        if ctx.enabled and device.type == "cuda":
            device = torch.device("cuda", ctx.local_rank)
            torch.cuda.set_device(device)
        if device.type == "cuda":
            torch.backends.cudnn.benchmark = True
        return _Run(dataclasses.replace(config), device, ctx, progress, command).run()
    finally:
        ctx.close()
