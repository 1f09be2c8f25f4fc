"""``export``: an index directory -> a self-contained VINN policy bundle for the runtime.

The bundle layout is described in ``holodex_cli.runtime.bundle`` (common part) and
``holodex_cli.runtime.vinn`` (VINN files). The encoder goes in three times: as an ONNX graph
(what the runtime's ONNX backend runs, no torch needed), as the bare state dict + arch name
(what its torch backend loads) and as a ``torch.export`` program (for other tools). The ONNX
graph (``holodex_cli.models.onnx_export``) is checked at export: ONNX Runtime's features equal
torch's within 1e-4 (relative to their scale) on the index's own frames (random inputs when the
dataset has moved).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from holodex_cli.artifacts import (MANIFEST, atomic_directory, hash_tree, provenance,
                                   refuse_output_over_inputs, seal_manifest, sha256_file,
                                   write_manifest)
from holodex_cli.errors import InputError, UsageError
from holodex_cli.knn.faiss_index import index_type_of, search_params, write_index
from holodex_cli.knn.index_store import load_index
from holodex_cli.knn.retrieval import VinnOptions, next_rows
from holodex_cli.models.encoder_store import EncoderSpec, load_encoder
from holodex_cli.models.onnx_export import encoder_onnx_fields
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.runtime import bundle as fmt
from holodex_cli.runtime.vinn import TABLES

log = logging.getLogger(__name__)
MAX_BATCH = 65536


@dataclass
class ExportConfig:
    """What ``export`` was asked for, resolved."""

    index: str = ""
    options: VinnOptions = field(default_factory=VinnOptions)


def resolve_options(given: Mapping[str, Any] | VinnOptions | None, default_k_ahead: int) -> VinnOptions:
    """Defaults, then the given (non-None) options; k_ahead defaults to the index's."""
    if isinstance(given, VinnOptions):
        given = dataclasses.asdict(given)
    changes = {k: v for k, v in (given or {}).items() if v is not None}
    try:
        opts = VinnOptions().replace(**changes)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if opts.k_ahead is None:
        opts = dataclasses.replace(opts, k_ahead=int(default_k_ahead))
    return opts


def fold_batchnorm(backbone: nn.Module) -> tuple[nn.Module, bool]:
    """An eval-mode copy with BatchNorm folded into the convolutions when the model traces
    (same function up to float rounding, ~1e-7 relative; a few % faster)."""
    model = copy.deepcopy(backbone).cpu().eval()
    try:
        from torch.fx.experimental.optimization import fuse

        return fuse(model), True
    except Exception as e:  # noqa: BLE001 - untraceable models are exported unfused
        log.info("BatchNorm not folded (%s); exporting the model as is", e.__class__.__name__)
        return model, False


def export_encoder_program(backbone: nn.Module, image_size: int, path: str | Path) -> dict[str, Any]:
    """torch.export the backbone (BatchNorm folded) with a dynamic batch and save it.

    The program keeps contiguous weights; the runtime converts them to channels-last after
    loading and feeds channels-last input (~10-15% faster batch-1 convolutions on CPU). The
    saved program is checked against the eager model in exactly that configuration.
    """
    backbone = backbone.cpu().eval()
    model, folded = fold_batchnorm(backbone)
    example = torch.randn(2, 3, image_size, image_size, generator=torch.Generator().manual_seed(0))
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    with torch.no_grad():
        program = torch.export.export(model, (example,), dynamic_shapes=({0: batch},))
        torch.export.save(program, str(path))
        module = torch.export.load(str(path)).module().to(memory_format=torch.channels_last)
        want = backbone(example)
        got = module(example.contiguous(memory_format=torch.channels_last))
    err = float((want - got).abs().max())
    scale = float(want.abs().max()) + 1e-6
    if not err <= 1e-4 * scale:
        raise RuntimeError(f"the exported encoder differs from eager by {err:.3g} (scale {scale:.3g})")
    return {"memory_format": "channels_last", "batchnorm_folded": folded, "max_abs_error": err}


def encoder_check_inputs(art, spec: EncoderSpec, cameras: list[str], count: int = 8) -> torch.Tensor | None:
    """Up to ``count`` of the index's own frames (every camera) as encoder input, or None when
    its dataset cannot be opened (moved or deleted)."""
    from holodex_cli.imageops import to_model_input

    try:
        from holodex_cli.io.dataset import Dataset

        ds = Dataset.open(art.manifest["dataset"]["path"])
        table = np.asarray(art.tables["dataset_row"])
        rows = np.unique(table[np.linspace(0, len(table) - 1, min(count, len(table))).astype(int)])
        frames = [np.asarray(ds.images(c)[rows]) for c in cameras]
    except (InputError, OSError, KeyError, ValueError, IndexError) as e:
        log.info("ONNX check on random inputs: the index's dataset cannot be read (%s)", e)
        return None
    return torch.cat([to_model_input(torch.from_numpy(np.ascontiguousarray(f)), spec.image_size,
                                     spec.mean, spec.std) for f in frames])


def write_vinn_bundle(directory: Path, *, backbone: nn.Module, spec: EncoderSpec,
                      cameras: list[str], camera_preprocess: dict[str, dict[str, Any]],
                      faiss_index, tables: Mapping[str, np.ndarray], options: VinnOptions,
                      joint_names: list[str], rate_hz: float, source: dict[str, Any] | None = None,
                      config: Any = None, command: str | None = None,
                      check_inputs: torch.Tensor | None = None) -> dict[str, Any]:
    """Write a VINN bundle into ``directory`` (which the caller makes atomic); the ONNX
    encoder is checked on ``check_inputs`` (encoder input, e.g. the index's frames)."""
    directory = Path(directory)
    (directory / "encoder").mkdir(parents=True, exist_ok=True)
    exported = export_encoder_program(backbone, spec.image_size, directory / fmt.ENCODER_PROGRAM)
    exported |= encoder_onnx_fields(backbone, spec.image_size, directory / fmt.ENCODER_ONNX,
                                    check_inputs)
    torch.save({k: v.detach().cpu().clone() for k, v in backbone.state_dict().items()},
               directory / fmt.ENCODER_STATE)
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
        encoder={"program": fmt.ENCODER_PROGRAM, "state_dict": fmt.ENCODER_STATE, "arch": spec.arch,
                 "feature_dim": spec.feature_dim, "image_size": spec.image_size,
                 "mean": list(spec.mean), "std": list(spec.std), "channel_order": "RGB",
                 "algo": spec.algo, "input": "float32 (N, 3, S, S), RGB, (x/255 - mean) / std",
                 "torch_version": torch.__version__, **exported},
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


def export_policy(index_path: str | Path, out: str | Path,
                  options: Mapping[str, Any] | VinnOptions | None = None, *, overwrite: bool = False,
                  progress: ProgressFactory = null_progress, command: str | None = None) -> dict[str, Any]:
    """Write a VINN bundle from an index directory; returns a summary."""
    index_path = Path(index_path)
    refuse_output_over_inputs(out, [index_path])
    art = load_index(index_path)
    index_k = int(art.manifest["config"]["k_ahead"])
    opts = resolve_options(options, index_k)
    backbone, spec, _ = load_encoder(art.encoder_dir)
    tables = {name: np.asarray(art.tables[name]) for name in TABLES}
    if opts.k_ahead != index_k:
        tables["next_row"] = next_rows(tables["episode"], opts.k_ahead)
    m = art.manifest
    source = {"index": {"path": str(index_path.resolve()),
                        "manifest_sha256": sha256_file(index_path / MANIFEST)},
              "encoder": {k: m["encoder"][k] for k in ("path", "manifest_sha256", "weights_sha256")},
              "dataset": m["dataset"]}
    cfg = ExportConfig(index=str(index_path), options=opts)
    with progress("exporting policy", total=1, unit="bundle") as task:
        with atomic_directory(out, overwrite, inputs=[index_path, art.encoder_dir]) as tmp:
            manifest = write_vinn_bundle(
                tmp, backbone=backbone, spec=spec, cameras=list(m["cameras"]),
                camera_preprocess=m["camera_preprocess"], faiss_index=art.faiss_index(),
                tables=tables, options=opts, joint_names=art.joint_names, rate_hz=float(m["hz"]),
                source=source, config=dataclasses.asdict(cfg), command=command,
                check_inputs=encoder_check_inputs(art, spec, list(m["cameras"])))
        task.advance(1)
    size = sum(p.stat().st_size for p in Path(out).rglob("*") if p.is_file())
    log.info("exported %s (%d frames, %s index)", out, art.num_rows, m["index"]["type"])
    return {"path": str(out), "type": "vinn", "rows": art.num_rows, "cameras": list(m["cameras"]),
            "options": dataclasses.asdict(opts), "index_type": m["index"]["type"],
            "size_bytes": size, "files": manifest["files"]}
