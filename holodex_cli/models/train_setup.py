"""Everything encoder training decides before the first step: data, split, resolved config.

:func:`prepare` opens the dataset, checks the request against it (cameras, batch size,
episodes), resolves every default in :class:`~holodex_cli.models.train_config.TrainConfig`,
loads and resizes the frames once and computes the normalisation statistics from the training
frames only. Held-out episodes are loaded separately and used for validation only.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from holodex_cli.errors import OutputExistsError, UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.models.backbones import BACKBONES
from holodex_cli.models.encoder_store import EncoderSpec, camera_preprocess_from_dataset
from holodex_cli.models.frames import channel_stats, load_frames, place
from holodex_cli.models.ssl import RANDOM, encoder_algos
from holodex_cli.models.train_config import (DEFAULT_LR, DEFAULT_WEIGHT_DECAY, TrainConfig,
                                             resolve_precision, split_episodes)
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)

DEFAULT_EPOCHS = 3  # passes over the training frames when neither epochs nor steps is given


@dataclass
class Prepared:
    config: TrainConfig  # fully resolved
    dataset: Dataset
    train_rows: np.ndarray
    val_rows: np.ndarray
    frames: torch.Tensor  # uint8 (samples, S, S, 3), on the device when it fits
    val_frames: torch.Tensor | None  # uint8, host memory
    spec: EncoderSpec  # feature_dim filled in once the backbone exists
    steps_per_epoch: int
    world_size: int

    @property
    def num_samples(self) -> int:
        return int(self.frames.shape[0])


def check_request(config: TrainConfig) -> None:
    config.validate()
    if config.algo not in encoder_algos():
        raise UsageError(f"unknown algorithm {config.algo!r}; choose one of "
                         f"{', '.join(encoder_algos())}")
    if config.algo == RANDOM:
        from holodex_cli.models.ssl.random_init import check_untrained_request

        check_untrained_request(config)
    if config.backbone not in BACKBONES:
        raise UsageError(f"unknown backbone {config.backbone!r}; choose one of {', '.join(BACKBONES)}")
    if config.pretrained is not None and not Path(config.pretrained).is_file():
        raise UsageError("`pretrained`: no such file", path=config.pretrained)
    if Path(config.out).exists() and not config.overwrite:
        raise OutputExistsError(config.out)


def prepare(config: TrainConfig, device: torch.device, world_size: int = 1,
            progress: ProgressFactory = null_progress, load_validation: bool = True) -> Prepared:
    check_request(config)
    ds = Dataset.open(config.dataset)
    cameras = list(config.cameras) or ds.cameras
    for cam in cameras:
        ds.camera(cam)  # raises a UsageError naming the dataset's cameras
    if len(set(cameras)) != len(cameras):
        raise UsageError(f"camera listed twice: {', '.join(cameras)}")
    train_eps, val_eps = split_episodes([e.index for e in ds.episodes], config.episodes,
                                         config.val_episodes)
    train_rows, val_rows = ds.rows(train_eps), ds.rows(val_eps)
    if not val_eps and config.val_episodes is None and config.algo != RANDOM:
        # (an explicit empty `val_episodes`, as a sweep's, is a choice: no warning)
        log.warning("%s: no held-out episode (the dataset has %d); training goes on without "
                    "validation figures, so nothing shows whether the encoder helps: record more "
                    "demos, or hold some out with `val_episodes`", ds.path, len(ds.episodes))
    n_samples = len(cameras) * len(train_rows)
    global_batch = config.batch_size * world_size
    untrained = config.algo == RANDOM  # no steps: the training-only fields stay unset
    if global_batch > n_samples and not untrained:
        procs = f" x {world_size} processes" if world_size > 1 else ""
        raise UsageError(f"`batch_size` {config.batch_size}{procs} is larger than the "
                         f"{n_samples} training frames (episodes {_span(train_eps)}, "
                         f"{len(cameras)} camera(s)); lower `batch_size`", path=ds.path)
    steps_per_epoch = 0 if untrained else n_samples // global_batch
    if untrained:
        epochs, steps = None, 0
    elif config.steps is not None:
        epochs, steps = None, int(config.steps)
    else:
        epochs = int(config.epochs or DEFAULT_EPOCHS)
        steps = epochs * steps_per_epoch
    lr = config.lr if config.lr is not None else (
        DEFAULT_LR[config.optimizer] * (1.0 if config.optimizer == "adam" else global_batch / 256))
    resolved = dataclasses.replace(
        config, cameras=cameras, episodes=train_eps, val_episodes=val_eps, epochs=epochs,
        steps=None if untrained else steps, lr=None if untrained else float(lr),
        weight_decay=None if untrained else float(
            config.weight_decay if config.weight_decay is not None
            else DEFAULT_WEIGHT_DECAY[config.optimizer]),
        warmup_steps=None if untrained else int(
            config.warmup_steps if config.warmup_steps is not None else round(0.05 * steps)),
        device=device.type, precision=resolve_precision(config.precision, device),
        channels_last=True if config.channels_last is None else bool(config.channels_last),
        dataset=str(Path(config.dataset)), out=str(Path(config.out)),
        pretrained=str(Path(config.pretrained)) if config.pretrained else None,
        method_options=dict(config.method_options))
    frames = load_frames(ds, cameras, train_rows, config.image_size, progress=progress)
    mean, std = channel_stats(frames)
    val_frames = (load_frames(ds, cameras, val_rows, config.image_size, progress=progress)
                  if len(val_rows) and load_validation else None)
    spec = EncoderSpec(arch=config.backbone, image_size=config.image_size, feature_dim=0,
                       input_stage=config.input_stage,
                       cameras=cameras, mean=mean, std=std, channel_order="RGB", algo=config.algo,
                       camera_preprocess=camera_preprocess_from_dataset(ds, cameras))
    if untrained:
        log.info("untrained encoder: normalisation from %d frames (%d episodes x %d camera(s)), "
                 "%d held-out rows", n_samples, len(train_eps), len(cameras), len(val_rows))
    else:
        log.info("training on %d frames (%d episodes x %d camera(s)), %d held-out rows; %d steps",
                 n_samples, len(train_eps), len(cameras), len(val_rows), steps)
    return Prepared(resolved, ds, train_rows, val_rows, place(frames, device), val_frames, spec,
                    steps_per_epoch, world_size)


def _span(episodes: list[int]) -> str:
    if len(episodes) <= 6:
        return ",".join(map(str, episodes))
    return f"{episodes[0]}..{episodes[-1]} ({len(episodes)})"
