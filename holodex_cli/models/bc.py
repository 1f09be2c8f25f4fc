"""Behaviour cloning baselines: an image encoder plus an MLP head predicting ``s_{t+k} - s_t``.

Two variants, both the paper's baselines:

- **BC**: encoder and head trained end to end from scratch on the demo frames.
- **BC-Rep**: the same head on a *frozen* self-supervised encoder. The encoder's parameters get
  no gradient and the encoder stays in eval mode even when the model is put in training mode,
  so its BatchNorm statistics do not drift towards the (tiny) BC training set.

Targets are z-scored per dimension with the training set's statistics; the network's output is
de-normalised inside ``forward`` so that ``BCNet(images, state)`` is an action in joint units.
Images enter as the normalised model input of :func:`holodex_cli.imageops.to_model_input`
(``(N, cameras, 3, S, S)``), the same mapping the VINN index and the runtime use.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from holodex_cli.errors import TrainingError, UsageError
from holodex_cli.imageops import to_model_input
from holodex_cli.models.backbones import build_backbone, input_stage_of
from holodex_cli.models.embed import embed
from holodex_cli.models.frames import STATS_SAMPLE, channel_stats
from holodex_cli.models.mlp import mlp
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)


@dataclass
class BCConfig:
    """How a BC / BC-Rep head is trained (saved in every artefact that holds one)."""

    arch: str = "resnet18"  # backbone for end-to-end BC (BC-Rep takes the encoder's)
    image_size: int = 96
    hidden_dim: int = 256
    num_layers: int = 2  # hidden layers of the MLP head
    use_state: bool = False  # also feed the (z-scored) joint state to the head
    steps: int = 300
    epochs: float | None = None  # when set: steps = ceil(epochs * frames / batch_size)
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 1e-4
    seed: int = 0
    device: str = "cpu"

    def validate(self) -> "BCConfig":
        if self.epochs is None and self.steps < 1:
            raise UsageError(f"`steps` must be >= 1, got {self.steps}")
        if self.epochs is not None and not self.epochs > 0:
            raise UsageError(f"`epochs` must be > 0, got {self.epochs}")
        for name in ("batch_size", "hidden_dim"):
            if getattr(self, name) < 1:
                raise UsageError(f"`{name}` must be >= 1, got {getattr(self, name)}")
        if self.num_layers < 0:
            raise UsageError(f"`num_layers` must be >= 0, got {self.num_layers}")
        if self.image_size < 16:
            raise UsageError(f"`image_size` must be >= 16, got {self.image_size}")
        if not self.lr > 0:
            raise UsageError(f"`lr` must be > 0, got {self.lr}")
        return self


@dataclass
class BCData:
    """Training frames of one or more cameras with their states and ``s_{t+k} - s_t`` targets."""

    images: Mapping[str, Any]  # camera -> (n, H, W, 3) uint8 RGB (an array or a RowView)
    states: np.ndarray  # (n, D) float32
    actions: np.ndarray  # (n, D) float32

    def __post_init__(self) -> None:
        n = len(self.states)
        if n == 0:
            raise UsageError("BC needs at least one training frame; the training set is empty")
        for cam, imgs in self.images.items():
            if len(imgs) != n:
                raise ValueError(f"camera {cam}: {len(imgs)} frames for {n} states")
        if self.actions.shape != self.states.shape:
            raise ValueError(f"actions {self.actions.shape} != states {self.states.shape}")

    @property
    def cameras(self) -> list[str]:
        return list(self.images)


class RowView:
    """``frames[rows]`` without copying them: indexing gathers from the (memory-mapped) frames."""

    def __init__(self, frames: np.ndarray, rows: np.ndarray):
        self.frames = frames
        self.rows = np.asarray(rows, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, idx: Any) -> np.ndarray:
        return np.asarray(self.frames[self.rows[idx]])


def bc_data(dataset: Any, rows: np.ndarray, cameras: Sequence[str], horizon: int | None = None
            ) -> BCData:
    """Frames (not copied), states and targets ``s_{t+k} - s_t`` (k = dataset skip by default)."""
    rows = np.asarray(rows, dtype=np.int64)
    states = np.asarray(dataset.states, dtype=np.float32)
    nxt = np.asarray(dataset.next_indices(horizon))
    return BCData(images={c: RowView(dataset.images(c), rows) for c in cameras},
                  states=states[rows].copy(), actions=(states[nxt[rows]] - states[rows]).copy())


class BCNet(nn.Module):
    """Encoder (shared across cameras) + MLP head; ``forward`` returns actions in joint units."""

    def __init__(self, encoder: nn.Module, num_cameras: int, state_dim: int, *,
                 hidden_dim: int = 256, num_layers: int = 2, use_state: bool = False,
                 frozen_encoder: bool = False):
        super().__init__()
        self.encoder = encoder
        self.feature_dim = int(encoder.feature_dim)
        self.num_cameras = num_cameras
        self.state_dim = state_dim
        self.use_state = use_state
        self.frozen_encoder = frozen_encoder
        in_dim = self.feature_dim * num_cameras + (state_dim if use_state else 0)
        self.head = mlp([in_dim] + [hidden_dim] * num_layers + [state_dim], batch_norm=False)
        f = self.feature_dim * num_cameras
        # Frozen features are standardised with training statistics (SSL features have
        # arbitrary scale); identity for end-to-end BC.
        self.register_buffer("feature_mean", torch.zeros(f))
        self.register_buffer("feature_std", torch.ones(f))
        self.register_buffer("state_mean", torch.zeros(state_dim))
        self.register_buffer("state_std", torch.ones(state_dim))
        self.register_buffer("action_mean", torch.zeros(state_dim))
        self.register_buffer("action_std", torch.ones(state_dim))
        if frozen_encoder:
            for p in self.encoder.parameters():
                p.requires_grad_(False)
            self.encoder.eval()

    def train(self, mode: bool = True) -> "BCNet":
        super().train(mode)
        if self.frozen_encoder:
            self.encoder.eval()  # BN statistics of a frozen encoder never update
        return self

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """(N, cameras, 3, S, S) model input -> (N, cameras * feature_dim) raw features."""
        n = images.shape[0]
        flat = images.reshape(n * self.num_cameras, *images.shape[2:])
        if self.frozen_encoder:
            with torch.no_grad():
                feats = self.encoder(flat)
        else:
            feats = self.encoder(flat)
        return feats.reshape(n, self.num_cameras * self.feature_dim)

    def head_forward(self, features: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Raw features (+ state) -> z-scored action prediction."""
        x = (features - self.feature_mean) / self.feature_std
        if self.use_state:
            x = torch.cat([x, (state - self.state_mean) / self.state_std], dim=1)
        return self.head(x)

    def forward(self, images: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        z = self.head_forward(self.features(images), state)
        return z * self.action_std + self.action_mean


@dataclass
class BCModel:
    """A trained BC / BC-Rep network with what is needed to feed it and its training curve."""

    net: BCNet
    cameras: list[str]
    image_size: int
    mean: list[float]  # image normalisation (per RGB channel, [0, 1] pixels)
    std: list[float]
    arch: str
    encoder_algo: str  # "bc" for end-to-end; the SSL method for BC-Rep
    config: BCConfig
    curve: list[dict[str, float]] = field(default_factory=list)
    input_stage: str = "rgb"  # the frozen encoder's (BC-Rep); end-to-end BC: "rgb"

    @property
    def frozen_encoder(self) -> bool:
        return self.net.frozen_encoder


def _model_input(images: Mapping[str, Any], cameras: Sequence[str], idx: np.ndarray,
                 image_size: int, mean: Sequence[float], std: Sequence[float],
                 device: torch.device) -> torch.Tensor:
    per_cam = [to_model_input(torch.from_numpy(np.ascontiguousarray(images[c][idx])).to(device),
                              image_size, mean, std) for c in cameras]
    return torch.stack(per_cam, dim=1)


def _std(x: np.ndarray) -> np.ndarray:
    s = x.std(axis=0)
    return np.where(s > 1e-6, s, 1.0).astype(np.float32)


def num_steps(config: BCConfig, frames: int) -> int:
    if config.epochs is not None:
        return max(1, math.ceil(config.epochs * frames / config.batch_size))
    return int(config.steps)


def train_bc(data: BCData, config: BCConfig, *, encoder: nn.Module | None = None,
             encoder_spec: Any = None, features: np.ndarray | None = None,
             progress: ProgressFactory = null_progress, description: str = "train BC",
             checkpoint: Callable[[int, dict[str, Any]], None] | None = None,
             checkpoint_every: int = 0, resume: Mapping[str, Any] | None = None) -> BCModel:
    """Train BC (no ``encoder``: a fresh ``config.arch`` backbone, end to end) or BC-Rep.

    ``checkpoint(step, state)`` is called every ``checkpoint_every`` steps (not after the last)
    with everything ``resume`` needs to continue bit for bit: the net, the optimiser, the batch
    generator, the step and the curve.

    BC-Rep: ``encoder`` is a trained SSL backbone (``encoder_spec`` its
    :class:`~holodex_cli.models.encoder_store.EncoderSpec`) kept frozen in eval mode.
    ``features`` may then carry its precomputed ``(n, cameras * feature_dim)`` features of
    ``data``'s frames (the ablation reuses the embeddings it already has); since a frozen
    eval-mode encoder is a fixed function, training on them is the same as running it per step.
    """
    config.validate()
    device = torch.device(config.device)
    torch.manual_seed(config.seed)
    cameras = data.cameras
    n, d = data.states.shape
    frozen = encoder is not None
    if frozen:
        if encoder_spec is None:
            raise ValueError("BC-Rep needs the encoder's spec (image size, normalisation)")
        image_size, mean, std = encoder_spec.image_size, list(encoder_spec.mean), list(encoder_spec.std)
        arch, algo = encoder_spec.arch, encoder_spec.algo
    else:
        image_size, arch, algo = config.image_size, config.arch, "bc"
        mean, std = channel_stats(data.images, sample=STATS_SAMPLE, seed=config.seed)
        encoder = build_backbone(config.arch)
    net = BCNet(encoder, len(cameras), d, hidden_dim=config.hidden_dim,
                num_layers=config.num_layers, use_state=config.use_state,
                frozen_encoder=frozen).to(device)
    a_mean, a_std = data.actions.mean(axis=0), _std(data.actions)
    net.action_mean.copy_(torch.from_numpy(a_mean))
    net.action_std.copy_(torch.from_numpy(a_std))
    net.state_mean.copy_(torch.from_numpy(data.states.mean(axis=0)))
    net.state_std.copy_(torch.from_numpy(_std(data.states)))
    if frozen and features is None:
        features = embed_frames(net, data.images, cameras, image_size, mean, std, device=device)
    if features is not None:
        features = np.asarray(features, dtype=np.float32)
        if features.shape != (n, net.feature_dim * len(cameras)):
            raise ValueError(f"features {features.shape} do not match {n} frames x "
                             f"{net.feature_dim * len(cameras)}")
        net.feature_mean.copy_(torch.from_numpy(features.mean(axis=0)))
        net.feature_std.copy_(torch.from_numpy(_std(features)))
        feats_t = torch.from_numpy(features).to(device)

    targets = torch.from_numpy((data.actions - a_mean) / a_std).to(device)
    states_t = torch.from_numpy(data.states).to(device)
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    steps = num_steps(config, n)
    gen = torch.Generator().manual_seed(config.seed)
    batch = min(config.batch_size, n)
    curve: list[dict[str, float]] = []
    start = 0
    if resume is not None:
        net.load_state_dict(resume["net"])
        opt.load_state_dict(resume["optimizer"])
        gen.set_state(resume["generator"])
        start, curve = int(resume["step"]), list(resume["curve"])
    net.train()
    t0 = time.perf_counter()
    with progress(description, total=steps, unit="step") as task:
        task.advance(start)
        for step in range(start, steps):
            idx = torch.randint(0, n, (batch,), generator=gen)
            if features is not None:
                pred = net.head_forward(feats_t[idx.to(device)], states_t[idx.to(device)])
            else:
                x = _model_input(data.images, cameras, idx.numpy(), image_size, mean, std, device)
                pred = net.head_forward(net.features(x), states_t[idx.to(device)])
            loss = torch.nn.functional.mse_loss(pred, targets[idx.to(device)])
            if not torch.isfinite(loss):
                raise TrainingError(f"BC loss became {loss.item()} at step {step}; "
                                    f"lower `bc_lr` (now {config.lr})")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            value = float(loss.detach())
            curve.append({"step": step, "loss": value,
                          "time_s": round(time.perf_counter() - t0, 4)})
            task.advance(1, loss=value)
            if checkpoint is not None and checkpoint_every and (step + 1) % checkpoint_every == 0 \
                    and step + 1 < steps:
                checkpoint(step + 1, {"net": net.state_dict(), "optimizer": opt.state_dict(),
                                      "generator": gen.get_state(), "step": step + 1, "curve": curve})
    net.eval()
    return BCModel(net=net.cpu(), cameras=list(cameras), image_size=image_size, mean=mean, std=std,
                   input_stage=input_stage_of(net.encoder),
                   arch=arch, encoder_algo=algo, config=config, curve=curve)


def embed_frames(net: BCNet, images: Mapping[str, Any], cameras: Sequence[str],
                 image_size: int, mean: Sequence[float], std: Sequence[float],
                 batch_size: int = 64, device: torch.device | str = "cpu") -> np.ndarray:
    """Raw (un-standardised) encoder features of frames, in eval mode: each camera's embeddings
    from ``models.embed.embed`` (the one batched inference loop), concatenated in camera order
    (the layout of ``BCNet.features``)."""
    spec = SimpleNamespace(image_size=image_size, mean=list(mean), std=list(std),
                           feature_dim=net.feature_dim)
    parts = [embed(net.encoder, spec, images[c], batch_size, device) for c in cameras]
    return np.concatenate(parts, axis=1) if parts else np.zeros((0, 0), np.float32)


@torch.inference_mode()
def predict_bc(model: BCModel, images: Mapping[str, Any] | None, states: np.ndarray,
               batch_size: int = 64, features: np.ndarray | None = None) -> np.ndarray:
    """Actions (joint units) for frames ``images`` at ``states``; ``features`` skips the encoder."""
    net = model.net.eval()
    states_t = torch.from_numpy(np.asarray(states, dtype=np.float32))
    if features is not None:
        z = net.head_forward(torch.from_numpy(np.asarray(features, dtype=np.float32)), states_t)
        return (z * net.action_std + net.action_mean).numpy()
    n = len(states_t)
    out = []
    for s in range(0, n, batch_size):
        idx = np.arange(s, min(n, s + batch_size))
        x = _model_input(images, model.cameras, idx, model.image_size, model.mean, model.std,
                         torch.device("cpu"))
        out.append(net(x, states_t[idx]).numpy())
    return np.concatenate(out) if out else np.zeros((0, net.state_dim), np.float32)


class BCHead(nn.Module):
    """The head alone, with its normalisation: (features, state) -> action in joint units.

    What a BC bundle exports beside the encoder (the runtime computes the features).
    """

    def __init__(self, net: BCNet):
        super().__init__()
        import copy

        self.head = copy.deepcopy(net.head).eval()
        self.use_state = net.use_state
        for name in ("feature_mean", "feature_std", "state_mean", "state_std", "action_mean",
                     "action_std"):
            self.register_buffer(name, getattr(net, name).detach().clone())

    def forward(self, features: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        x = (features - self.feature_mean) / self.feature_std
        if self.use_state:
            x = torch.cat([x, (state - self.state_mean) / self.state_std], dim=1)
        return self.head(x) * self.action_std + self.action_mean
