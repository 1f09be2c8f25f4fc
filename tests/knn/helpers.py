"""Building blocks for the knn and runtime tests: a random-init encoder, an index, a bundle."""

from __future__ import annotations

from pathlib import Path

import torch

from holodex_cli.artifacts import atomic_directory
from holodex_cli.knn.build import build_index
from holodex_cli.knn.export import export_policy
from holodex_cli.knn.index_store import IndexConfig
from holodex_cli.models.backbones import build_backbone
from holodex_cli.models.encoder_store import EncoderSpec, camera_preprocess_from_dataset, save_encoder

MEAN = [0.5, 0.45, 0.4]
STD = [0.25, 0.25, 0.25]


def make_encoder(path: Path, dataset, cameras=("cam_1",), image_size: int = 32, seed: int = 0) -> Path:
    """A random-init "small" backbone saved as an encoder artefact (no training code needed)."""
    torch.manual_seed(seed)
    backbone = build_backbone("small")
    spec = EncoderSpec(arch="small", image_size=image_size, feature_dim=backbone.feature_dim,
                       cameras=list(cameras), mean=MEAN, std=STD,
                       camera_preprocess=camera_preprocess_from_dataset(dataset, list(cameras)))
    with atomic_directory(path) as tmp:
        save_encoder(tmp, backbone, spec)
    return path


def make_bundle(root: Path, dataset, *, index_type: str = "flat", options=None, name: str = "policy",
                **index_options) -> Path:
    """encoder -> index -> bundle under ``root``; returns the bundle path."""
    enc = root / f"{name}_encoder"
    if not enc.exists():
        make_encoder(enc, dataset)
    build_index(dataset.path, enc, root / f"{name}_index", IndexConfig(index_type=index_type, **index_options))
    export_policy(root / f"{name}_index", root / name, options or {})
    return root / name
