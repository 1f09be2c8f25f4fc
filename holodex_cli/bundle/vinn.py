"""The VINN bundle writer (``policy.type`` "vinn"): the encoder (``holodex_cli.bundle.encoder``),
``index/index.faiss`` and ``tables/*.npy`` (``holodex_cli.vinn_core.vinn.TABLES``, and from
format 5 ``tables/command.npy`` where the dataset recorded commanded joint targets); what
``holodex_cli.runtime.vinn`` reads.

Optionally (``Int8Request``, ``holodex export --quantize int8``) an int8 copy of the ONNX encoder,
``encoder/encoder.int8.onnx`` (format 4), that the runtime uses only when asked
(``Policy.load(path, precision="int8")``). It is kept only if it leaves retrieval as it was on
the index's own frames: their int8 embeddings, searched in the bundle's index, must find the
same nearest row as their stored (float, torch) embeddings for at least ``INT8_MIN_AGREEMENT``
of them, with every embedding within ``INT8_MAX_REL_ERROR`` (relative L2) of the stored one;
else ``OnnxExportError`` and no bundle. Both figures go in the manifest.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from holodex_cli.artefact_kinds import POLICY
from holodex_cli.artifacts import hash_tree, provenance, seal_manifest
from holodex_cli.camera_preprocess import CameraPreprocess, preprocess_dicts
from holodex_cli.bundle import format as fmt
from holodex_cli.bundle.format import INT8_MAX_REL_ERROR, INT8_MIN_AGREEMENT
from holodex_cli.bundle.encoder import encoder_manifest, write_encoder
from holodex_cli.models.encoder_store import EncoderSpec
from holodex_cli.vinn_core.faiss_index import index_type_of, reconstruct, search_params, write_index
from holodex_cli.vinn_core.retrieval import VinnOptions
from holodex_cli.vinn_core.vinn import OPTIONAL_TABLES, TABLES


@dataclass
class Int8Request:
    """Ask for an int8 encoder: the index's own frames to calibrate on and check with."""

    frames: np.ndarray  # (C * n, 3, S, S) float32 encoder input, camera-major (camera 1's n, ...)
    rows: np.ndarray  # (n,) the index rows those frames are
    calibrate_on: int = 64  # frames (spread over ``rows``) whose activations set the int8 ranges


def _int8_embeddings(path: Path, frames: np.ndarray, cameras: int) -> np.ndarray:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    session = ort.InferenceSession(path.read_bytes(), sess_options=opts,
                                   providers=["CPUExecutionProvider"])
    out = np.concatenate([session.run(None, {"images": frames[i:i + 64]})[0]
                          for i in range(0, len(frames), 64)])
    n = len(frames) // cameras
    return np.ascontiguousarray(out.reshape(cameras, n, -1).transpose(1, 0, 2).reshape(n, -1),
                                dtype=np.float32)


def write_int8_encoder(directory: Path, request: Int8Request, faiss_index, cameras: int
                       ) -> dict[str, Any]:
    """Quantize the bundle's ONNX encoder, check it on the request's frames (module docstring);
    the manifest's int8 fields, or OnnxExportError."""
    from holodex_cli.bundle.onnx_export import OnnxExportError, quantize_onnx_int8

    frames = np.ascontiguousarray(request.frames, dtype=np.float32)
    rows = np.asarray(request.rows, dtype=np.int64)
    if len(frames) != cameras * len(rows) or len(rows) == 0:
        raise ValueError(f"int8 check frames ({len(frames)}) must be {cameras} camera(s) x "
                         f"{len(rows)} rows")
    pick = np.unique(np.linspace(0, len(rows) - 1, min(request.calibrate_on, len(rows))).astype(int))
    calib = frames.reshape(cameras, len(rows), *frames.shape[1:])[:, pick].reshape(-1, *frames.shape[1:])
    path = directory / fmt.ENCODER_INT8_ONNX
    fields = quantize_onnx_int8(directory / fmt.ENCODER_ONNX, path, calib)
    got = _int8_embeddings(path, frames, cameras)
    stored = np.stack([reconstruct(faiss_index, int(r)) for r in rows]).astype(np.float32)
    rel = np.linalg.norm(got - stored, axis=1) / np.maximum(np.linalg.norm(stored, axis=1), 1e-12)
    nearest_int8 = faiss_index.search(got, 1)[1][:, 0]
    best_sq, nearest_float = (a[:, 0] for a in faiss_index.search(stored, 1))
    # the same row, or an exact tie of it (a duplicate frame: the same distance from the stored
    # embedding, so the float search could have returned it as well)
    picked = np.stack([reconstruct(faiss_index, int(r)) for r in nearest_int8]).astype(np.float32)
    picked_sq = ((picked - stored) ** 2).sum(axis=1)
    tie = picked_sq <= best_sq + 1e-6 * np.maximum((stored ** 2).sum(axis=1), 1e-12)
    agreement = float(np.mean((nearest_int8 == nearest_float) | tie))
    check = {"int8_checked_on": int(len(rows)), "int8_nearest_agreement": agreement,
             "int8_max_rel_error": float(rel.max()), "int8_median_rel_error": float(np.median(rel)),
             "int8_min_agreement": INT8_MIN_AGREEMENT, "int8_rel_error_bound": INT8_MAX_REL_ERROR}
    if agreement < INT8_MIN_AGREEMENT or not float(rel.max()) <= INT8_MAX_REL_ERROR:
        path.unlink()
        raise OnnxExportError(
            f"the int8 encoder changes retrieval on the index's own frames: the same nearest row "
            f"for {agreement:.1%} of {len(rows)} (need {INT8_MIN_AGREEMENT:.0%}), embeddings within "
            f"{rel.max():.3g} relative error (bound {INT8_MAX_REL_ERROR}); export without int8")
    return {"onnx_int8": fmt.ENCODER_INT8_ONNX, **fields, **check}


def write_vinn_bundle(directory: Path, *, backbone: nn.Module, spec: EncoderSpec,
                      cameras: list[str], camera_preprocess: Mapping[str, CameraPreprocess],
                      faiss_index, tables: Mapping[str, np.ndarray], options: VinnOptions,
                      joint_names: list[str], rate_hz: float, source: dict[str, Any] | None = None,
                      config: Any = None, command: str | None = None,
                      check_inputs: torch.Tensor | None = None,
                      int8: Int8Request | None = None) -> dict[str, Any]:
    """Write a VINN bundle into ``directory`` (which the caller makes atomic); the ONNX
    encoder is checked on ``check_inputs`` (encoder input, e.g. the index's frames); with
    ``int8``, also an int8 encoder checked on the index's own frames (module docstring)."""
    directory = Path(directory)
    program, onnx = write_encoder(directory, backbone, spec.image_size, check_inputs)
    if int8 is not None:
        if "onnx" not in onnx:
            from holodex_cli.bundle.onnx_export import OnnxExportError

            raise OnnxExportError(f"no int8 encoder without a float ONNX one ({onnx.get('onnx_error')})")
        onnx = onnx | write_int8_encoder(directory, int8, faiss_index, len(cameras))
    (directory / "index").mkdir(exist_ok=True)
    write_index(faiss_index, directory / "index" / "index.faiss")
    (directory / "tables").mkdir(exist_ok=True)
    table_files = {}
    for name in TABLES + tuple(n for n in OPTIONAL_TABLES if n in tables):
        table_files[name] = f"tables/{name}.npy"
        np.save(directory / table_files[name], np.ascontiguousarray(tables[name]))
    opts = dataclasses.asdict(options)
    manifest = POLICY.write_manifest(
        directory,
        policy={"type": "vinn", "options": opts},
        encoder=encoder_manifest(arch=spec.arch, feature_dim=spec.feature_dim,
                                 image_size=spec.image_size, mean=spec.mean, std=spec.std,
                                 algo=spec.algo, input_stage=spec.input_stage,
                                 **(program | onnx)),
        preprocess={"cameras": list(cameras), "camera_preprocess": preprocess_dicts(camera_preprocess),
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
