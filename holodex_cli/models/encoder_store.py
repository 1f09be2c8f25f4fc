"""The encoder artefact: a bare backbone's weights plus everything needed to feed it.

Directory layout::

    manifest.json   kind "encoder": spec (below), training config, provenance, final figures
    backbone.pt     the bare backbone's state dict (no wrapper prefixes), loaded strictly
    curve.csv       the training curve (step, epoch, loss, ...), also in curve.json

The spec records the architecture, the input size, channel order (always RGB), the
normalisation and, per camera, how the dataset's frames were cut from the raw images, so that
a live image can be prepared exactly as the training frames were.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from holodex_cli.artefact_kinds import ENCODER
from holodex_cli.artifacts import sha256_file
from holodex_cli.camera_preprocess import CameraPreprocess, preprocess_table
from holodex_cli.errors import InputError, IntegrityError, UsageError
from holodex_cli.models.backbones import build_backbone

WEIGHTS = "backbone.pt"


@dataclass
class EncoderSpec:
    arch: str
    image_size: int  # square model input, pixels
    feature_dim: int
    cameras: list[str]
    mean: list[float]  # per RGB channel, on [0, 1] pixel values
    std: list[float]
    channel_order: str = "RGB"
    algo: str = "none"  # byol | simclr | vicreg | mocov3 | random (untrained; "none" before) | bc
    # per camera: how the dataset's frames were made from the raw images
    camera_preprocess: dict[str, CameraPreprocess] = field(default_factory=dict)
    input_stage: str = "rgb"  # models.backbones.InputStage, inside the network ("rgb" before 0.4)

    def __post_init__(self) -> None:
        self.camera_preprocess = preprocess_table(self.camera_preprocess)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "EncoderSpec":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def camera_preprocess_from_dataset(dataset: Any, cameras: list[str]) -> dict[str, CameraPreprocess]:
    """How each camera's stored frames were made from the raw images (from the dataset)."""
    return {name: dataset.camera(name).preprocess for name in cameras}


def save_encoder(directory: str | Path, backbone: nn.Module, spec: EncoderSpec,
                 **manifest_fields: Any) -> dict[str, Any]:
    """Write weights and manifest into ``directory`` (which the caller makes atomic)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in backbone.state_dict().items()}
    torch.save(state, directory / WEIGHTS)
    return ENCODER.write_manifest(directory, spec=dataclasses.asdict(spec),
                                  weights_sha256=sha256_file(directory / WEIGHTS), **manifest_fields)


def load_encoder(directory: str | Path, device: str | torch.device = "cpu"
                 ) -> tuple[nn.Module, EncoderSpec, dict[str, Any]]:
    """(backbone in eval mode, spec, manifest); the weights must hash to the manifest's sha256
    (IntegrityError: the encoder was altered) and match the architecture exactly."""
    directory = Path(directory)
    manifest = ENCODER.read_manifest(directory)
    spec = EncoderSpec.from_dict(manifest["spec"])
    weights = directory / WEIGHTS
    if not weights.is_file():
        raise InputError(f"encoder is missing {WEIGHTS}", path=directory)
    if sha256_file(weights) != manifest["weights_sha256"]:
        raise IntegrityError(f"{WEIGHTS} does not match the sha256 in its manifest; the encoder "
                             f"was altered, re-train or restore it", path=directory)
    try:
        backbone = build_backbone(spec.arch, spec.input_stage)
    except UsageError as e:  # a manifest naming a stage or backbone this version does not know
        raise InputError(str(e), path=directory) from None
    state = torch.load(weights, map_location="cpu", weights_only=True)
    result = backbone.load_state_dict(state, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise InputError(f"{WEIGHTS} does not match architecture {spec.arch}: missing "
                         f"{result.missing_keys[:5]}, unexpected {result.unexpected_keys[:5]}",
                         path=directory)
    return backbone.to(device).eval(), spec, manifest
