"""The VINN bundle writer (``policy.type`` "vinn"): the encoder (``holodex_cli.bundle.encoder``),
``index/index.faiss`` and ``tables/*.npy`` (``holodex_cli.vinn_core.vinn.TABLES``); what
``holodex_cli.runtime.vinn`` reads."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from holodex_cli.artifacts import hash_tree, provenance, seal_manifest, write_manifest
from holodex_cli.bundle import format as fmt
from holodex_cli.bundle.encoder import encoder_manifest, write_encoder
from holodex_cli.models.encoder_store import EncoderSpec
from holodex_cli.vinn_core.faiss_index import index_type_of, search_params, write_index
from holodex_cli.vinn_core.retrieval import VinnOptions
from holodex_cli.vinn_core.vinn import TABLES


def write_vinn_bundle(directory: Path, *, backbone: nn.Module, spec: EncoderSpec,
                      cameras: list[str], camera_preprocess: dict[str, dict[str, Any]],
                      faiss_index, tables: Mapping[str, np.ndarray], options: VinnOptions,
                      joint_names: list[str], rate_hz: float, source: dict[str, Any] | None = None,
                      config: Any = None, command: str | None = None,
                      check_inputs: torch.Tensor | None = None) -> dict[str, Any]:
    """Write a VINN bundle into ``directory`` (which the caller makes atomic); the ONNX
    encoder is checked on ``check_inputs`` (encoder input, e.g. the index's frames)."""
    directory = Path(directory)
    program, onnx = write_encoder(directory, backbone, spec.image_size, check_inputs)
    (directory / "index").mkdir(exist_ok=True)
    write_index(faiss_index, directory / "index" / "index.faiss")
    (directory / "tables").mkdir(exist_ok=True)
    table_files = {}
    for name in TABLES:
        table_files[name] = f"tables/{name}.npy"
        np.save(directory / table_files[name], np.ascontiguousarray(tables[name]))
    opts = dataclasses.asdict(options)
    manifest = write_manifest(
        directory, fmt.KIND, fmt.FORMAT_VERSION,
        policy={"type": "vinn", "options": opts},
        encoder=encoder_manifest(arch=spec.arch, feature_dim=spec.feature_dim,
                                 image_size=spec.image_size, mean=spec.mean, std=spec.std,
                                 algo=spec.algo, **(program | onnx)),
        preprocess={"cameras": list(cameras), "camera_preprocess": camera_preprocess,
                    "channel_order": "RGB"},
        joint_names=list(joint_names),
        rate_hz=float(rate_hz),
        vinn={"index": "index/index.faiss", "index_type": index_type_of(faiss_index),
              "index_params": search_params(faiss_index), "num_rows": int(faiss_index.ntotal),
              "k_ahead": int(options.k_ahead), "tables": table_files},
        source=source or {},
        config=config if config is not None else {},
        provenance=provenance(command),
        files=hash_tree(directory),
    )
    seal_manifest(directory)
    return manifest
