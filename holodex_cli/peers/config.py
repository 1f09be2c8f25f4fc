"""What ``holodex train-policy --policy act|diffusion`` trains, as a typed config (no lerobot here).

Defaults are sized for 30 demos at 5 Hz on 2 CPU cores (README "Peers"); where they differ from
LeRobot's own (its ACT and Diffusion Policy defaults are sized for a GPU and for 50 Hz data), the
field's comment says what LeRobot uses and why ours differs. ``model="lerobot"`` keeps LeRobot's
network sizes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from holodex_cli.errors import UsageError

PEER_POLICIES = ("act", "diffusion")
MODEL_SIZES = ("small", "lerobot")
# auto: the commanded targets where the dataset has them (as VINN's --target auto), else the state
ACTIONS = ("auto", "command", "next")
MAX_IMAGE_SIZE = 96  # the default image size is the stored one, at most this

# network sizes: "small" (CPU-sized; measured in docs/results.md) or LeRobot's defaults
ACT_MODELS = {
    "small": {"dim_model": 256, "n_heads": 4, "dim_feedforward": 1024, "n_encoder_layers": 2,
              "n_vae_encoder_layers": 2},
    "lerobot": {},
}
DIFFUSION_MODELS = {
    "small": {"down_dims": (128, 256, 512)},  # LeRobot: (512, 1024, 2048), ~260M parameters
    "lerobot": {},
}


@dataclass
class PeerConfig:
    dataset: str
    out: str
    policy: str = "act"
    model: str = "small"
    # LeRobot's examples train ACT for 100k steps and Diffusion Policy for 200k on a GPU; 2000
    # steps at batch 8 take ~10-35 min on 2 cores (docs/results.md)
    steps: int = 2000
    batch_size: int = 8
    lr: float | None = None  # None: ACT 1e-4 (LeRobot 1e-5, for 100k steps), diffusion 1e-4 (LeRobot's)
    image_size: int | None = None  # square; None: the stored size, at most MAX_IMAGE_SIZE
    action: str = "auto"
    episodes: list[int] | None = None  # the dataset's episodes to train on; None: all
    # ACT: actions predicted per inference; LeRobot's 100 is 20 s at 5 Hz, longer than an episode
    chunk_size: int = 20
    # actions executed before the next inference; None: ACT 5 (1 s at 5 Hz; LeRobot runs the whole
    # chunk, 100), diffusion 8 (LeRobot's); at most what one inference predicts
    n_action_steps: int | None = None
    horizon: int = 16  # diffusion: actions denoised per inference (LeRobot's)
    n_obs_steps: int = 2  # diffusion: observations it conditions on (LeRobot's)
    # diffusion: DDIM with 10 denoising steps at inference (LeRobot: DDPM, 100 steps)
    inference_steps: int = 10
    device: str = "auto"
    seed: int = 0
    checkpoint_every: int = 500  # steps; 0: never
    keep_checkpoints: bool = False
    log_every: int = 10
    tensorboard: bool = False  # TensorBoard events: OUT.ckpt/tensorboard/ live, then OUT/tensorboard/
    resume: bool = False
    overwrite: bool = False
    num_threads: int | None = None

    def validate(self) -> "PeerConfig":
        if self.policy not in PEER_POLICIES:
            raise UsageError(f"unknown peer policy {self.policy!r}; choose one of {', '.join(PEER_POLICIES)}")
        if self.model not in MODEL_SIZES:
            raise UsageError(f"unknown model size {self.model!r}; choose one of {', '.join(MODEL_SIZES)}")
        if self.action not in ACTIONS:
            raise UsageError(f"unknown action {self.action!r}; choose one of {', '.join(ACTIONS)}")
        for name in ("steps", "batch_size", "chunk_size", "horizon", "n_obs_steps", "inference_steps"):
            if getattr(self, name) < 1:
                raise UsageError(f"`{name}` must be >= 1, got {getattr(self, name)}")
        if self.image_size is not None and not 32 <= self.image_size <= 512:
            raise UsageError(f"`image_size` must be within 32..512, got {self.image_size}")
        if self.lr is not None and not self.lr > 0:
            raise UsageError(f"`lr` must be > 0, got {self.lr}")
        if self.episodes is not None and not self.episodes:
            raise UsageError("`episodes` is empty; give the episodes to train on, or none for all")
        if self.checkpoint_every < 0:
            raise UsageError(f"`checkpoint_every` must be >= 0, got {self.checkpoint_every}")
        steps = self.n_action_steps
        if steps is not None:
            limit = self.chunk_size if self.policy == "act" else self.horizon - self.n_obs_steps + 1
            if not 1 <= steps <= limit:
                raise UsageError(f"`n_action_steps` must be within 1..{limit} for {self.policy} "
                                 f"({'chunk_size' if self.policy == 'act' else 'horizon - n_obs_steps + 1'}), "
                                 f"got {steps}")
        if self.policy == "diffusion" and self.horizon % 4:
            raise UsageError(f"`horizon` must be a multiple of 4 for diffusion (its U-Net halves it "
                             f"twice), got {self.horizon}")
        return self

    def resolved_action_steps(self) -> int:
        if self.n_action_steps is not None:
            return int(self.n_action_steps)
        return min(5, self.chunk_size) if self.policy == "act" else min(8, self.horizon - self.n_obs_steps + 1)

    def resolved_lr(self) -> float:
        return float(self.lr) if self.lr is not None else 1e-4


# fields that may change between a run and its --resume
RESUME_FREE_FIELDS = ("resume", "overwrite", "checkpoint_every", "keep_checkpoints", "out",
                      "num_threads", "log_every", "device", "tensorboard")


def fingerprint(config: PeerConfig) -> dict[str, Any]:
    d = dataclasses.asdict(config)
    for k in RESUME_FREE_FIELDS:
        d.pop(k, None)
    return d
