"""The encoder-training configuration and its resolution (defaults that depend on the inputs).

``TrainConfig`` is what the user asked for; :func:`resolve` fills every ``None`` (device,
precision, learning rate, episode split, ...) so that the manifest records what actually ran.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import Any

import torch

from holodex_cli.io.dataset import parse_index_list  # noqa: F401 (re-export)
from holodex_cli.errors import UsageError
from holodex_cli.models.augment import preset
from holodex_cli.models.backbones import check_input_stage

log = logging.getLogger(__name__)

OPTIMIZERS = ("adam", "sgd", "lars")
PRECISIONS = ("auto", "fp32", "bf16", "fp16")
SCHEDULES = ("cosine", "constant")

# lr for adam is absolute; for sgd / lars it is per 256 images of global batch (linear scaling)
DEFAULT_LR = {"adam": 3e-4, "sgd": 0.05, "lars": 0.2}
DEFAULT_WEIGHT_DECAY = {"adam": 0.0, "sgd": 1e-4, "lars": 1.5e-6}

# Fields that may differ between a run and its --resume without changing the result.
RESUME_FREE_FIELDS = ("resume", "overwrite", "checkpoint_every", "keep_checkpoints", "out",
                      "num_threads", "val_every", "tensorboard")


@dataclass
class TrainConfig:
    dataset: str
    out: str
    algo: str = "byol"
    cameras: list[str] = field(default_factory=list)  # empty: every camera of the dataset
    # Defaults sized for a CPU (docs/results.md: 30 demos, 3 cameras, about 5 min on 2 cores):
    # the small CNN pooled to a 2 x 2 grid at 64 px retrieves the object's pose better than a
    # globally pooled one, and ResNet-18 trains ~10x slower here. Pass --backbone resnet18
    # --image-size 96 --epochs 100 for the paper's setting on a GPU.
    backbone: str = "small-spatial"
    pretrained: str | None = None
    image_size: int = 64
    # what runs on the normalised image before the backbone (models.backbones.INPUT_STAGES):
    # "rgb" (nothing), "standardize" (each image's own mean and spread out), "gray" (luma, then so)
    input_stage: str = "rgb"
    epochs: int | None = None  # exactly one of epochs / steps; neither: DEFAULT_EPOCHS (3)
    steps: int | None = None
    batch_size: int = 32  # per process
    lr: float | None = None
    optimizer: str = "adam"
    weight_decay: float | None = None
    lr_schedule: str = "cosine"
    warmup_steps: int | None = None  # None: 5% of the steps
    # no random resized crop: the object keeps its place in both views. Against "vinn" (the same
    # plus the crop, the default until this release), over three encoder seeds on the development
    # seeds (docs/results.md): rotate level, can-spin's unseen cans 62% -> 74%, training objects
    # of can-spin and spin 96% -> 92-93%
    augment: str = "holodex"
    device: str = "auto"
    precision: str = "auto"  # auto: bf16 where the hardware has it (CUDA, AVX512-BF16/AMX CPUs)
    channels_last: bool | None = None  # None: on
    episodes: list[int] | None = None  # training episodes; None: all but val_episodes
    val_episodes: list[int] | None = None  # None: the complement of episodes, or the last 20%
    val_every: int = 1  # epochs between validations (0: only at the end)
    val_k: int = 5  # the k reported as the headline validation figure
    val_k_max: int = 10
    val_weighting: str = "softmax"
    val_temperature: float = 1.0
    val_mode: str = "current"  # vinn_core.offline mode: "current" (deployed rule) or "relative"
    checkpoint_every: int = 500  # steps; 0: never
    keep_checkpoints: bool = False  # keep OUT.ckpt/ after a successful run
    log_every: int = 10
    tensorboard: bool = False  # TensorBoard event files (OUT.ckpt/tensorboard/, then OUT/tensorboard/)
    seed: int = 0
    resume: bool = False
    overwrite: bool = False
    num_threads: int | None = None  # torch / FAISS CPU threads; None: all cores
    method_options: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> "TrainConfig":
        """Checks that need no data."""
        if self.optimizer not in OPTIMIZERS:
            raise UsageError(f"unknown optimizer {self.optimizer!r}; choose one of {', '.join(OPTIMIZERS)}")
        if self.lr_schedule not in SCHEDULES:
            raise UsageError(f"unknown lr schedule {self.lr_schedule!r}; choose one of "
                             f"{', '.join(SCHEDULES)}")
        if self.epochs is not None and self.steps is not None:
            raise UsageError("give either `epochs` or `steps`, not both")
        for name in ("epochs", "steps"):
            v = getattr(self, name)
            if v is not None and v <= 0:
                raise UsageError(f"`{name}` must be > 0, got {v}")
        if self.batch_size < 2:
            raise UsageError(f"`batch_size` must be >= 2 (batch statistics), got {self.batch_size}")
        if self.image_size < 16:
            raise UsageError(f"`image_size` must be >= 16, got {self.image_size}")
        if self.lr is not None and not self.lr > 0:
            raise UsageError(f"`lr` must be > 0, got {self.lr}")
        preset(self.augment)
        check_input_stage(self.input_stage)
        return self


def cpu_has_fast_bf16() -> bool:
    for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"):
        fn = getattr(torch.cpu, probe, None)
        try:
            if fn is not None and fn():
                return True
        except Exception:  # noqa: BLE001 - a probe that fails means "unknown": stay with fp32
            pass
    return False


def resolve_precision(name: str, device: torch.device) -> str:
    if name not in PRECISIONS:
        raise UsageError(f"unknown precision {name!r}; choose one of {', '.join(PRECISIONS)}")
    if name == "auto":
        if device.type == "cuda":
            return "bf16" if torch.cuda.is_bf16_supported() else "fp16"
        if device.type == "cpu":
            return "bf16" if cpu_has_fast_bf16() else "fp32"
        return "fp32"
    if name == "fp16" and device.type == "cpu":
        raise UsageError("`precision` fp16 needs a GPU; use bf16 (or fp32) on the CPU")
    return name


def split_episodes(every: list[int], episodes: list[int] | None,
                   val_episodes: list[int] | None) -> tuple[list[int], list[int]]:
    """Training and held-out episode numbers (from the dataset's ``every``); never overlapping."""
    every = list(every)
    num_episodes = len(every)
    if episodes is None and val_episodes is None:
        n_val = int(round(0.2 * num_episodes)) if num_episodes >= 2 else 0
        n_val = max(1, n_val) if num_episodes >= 2 else 0
        return every[:num_episodes - n_val], every[num_episodes - n_val:]
    if episodes is None:
        held = set(val_episodes or [])
        episodes = [e for e in every if e not in held]
    if val_episodes is None:
        used = set(episodes)
        val_episodes = [e for e in every if e not in used]
    episodes, val_episodes = list(dict.fromkeys(episodes)), list(dict.fromkeys(val_episodes))
    overlap = sorted(set(episodes) & set(val_episodes))
    if overlap:
        raise UsageError(f"episodes {overlap} are in both `episodes` and `val_episodes`; "
                         "held-out episodes must never reach the encoder")
    if not episodes:
        raise UsageError("no training episodes left; check `episodes` / `val_episodes`")
    return list(episodes), list(val_episodes)


def fingerprint(c: TrainConfig) -> dict[str, Any]:
    """The fields that determine the result (for checking that --resume continues the same run)."""
    d = dataclasses.asdict(c)
    for k in RESUME_FREE_FIELDS:
        d.pop(k, None)
    return d
