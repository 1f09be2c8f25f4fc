"""``export``: an index directory -> a self-contained VINN policy bundle for the runtime.

The bundle layout is described in ``holodex_cli.bundle.format`` (common part) and
``holodex_cli.runtime.vinn`` (VINN files); ``holodex_cli.bundle.vinn`` writes it. The encoder
goes in three times (``holodex_cli.bundle.encoder``); its ONNX graph is checked at export: ONNX
Runtime's features equal torch's within 1e-4 (relative to their scale) on the index's own frames
(random inputs when the dataset has moved). ``quantize="int8"`` adds an int8 copy of it,
calibrated on and checked against up to ``INT8_FRAMES`` of the index's own frames
(``holodex_cli.bundle.vinn.Int8Request``): an option the runtime uses only when asked.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from holodex_cli.artifacts import MANIFEST, atomic_directory, check_new_output, sha256_file
from holodex_cli.camera_preprocess import preprocess_table
from holodex_cli.bundle.onnx_export import OnnxExportError
from holodex_cli.bundle.vinn import Int8Request, write_vinn_bundle
from holodex_cli.errors import InputError, UsageError
from holodex_cli.knn.index_store import load_index
from holodex_cli.models.encoder_store import EncoderSpec, load_encoder
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.vinn_core.retrieval import VinnOptions, next_rows
from holodex_cli.vinn_core.vinn import OPTIONAL_TABLES, TABLES

log = logging.getLogger(__name__)


@dataclass
class ExportConfig:
    """What ``export`` was asked for, resolved."""

    index: str = ""
    options: VinnOptions = field(default_factory=VinnOptions)
    quantize: str | None = None  # "int8": also an int8 encoder (an option at load)

    def validate(self) -> "ExportConfig":
        if self.quantize is not None and self.quantize not in QUANTIZE:
            raise UsageError(f"unknown quantization {self.quantize!r}; choose "
                             f"{', '.join(QUANTIZE)} (or none)")
        try:
            self.options.validate()
        except ValueError as e:
            raise UsageError(str(e)) from None
        return self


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


QUANTIZE = ("int8",)
INT8_FRAMES = 256  # index frames the int8 encoder is checked on (calibrated on 64 of them)


def index_frames(art, spec: EncoderSpec, cameras: list[str], count: int
                 ) -> tuple[torch.Tensor, np.ndarray] | None:
    """Up to ``count`` of the index's own frames, spread over it, as encoder input (camera-major:
    every camera's frames in turn) and their index rows; None when its dataset cannot be opened
    (moved or deleted)."""
    from holodex_cli.imageops import to_model_input

    try:
        from holodex_cli.io.dataset import Dataset

        ds = Dataset.open(art.manifest["dataset"]["path"])
        table = np.asarray(art.tables["dataset_row"])
        pos = np.unique(np.linspace(0, len(table) - 1, min(count, len(table))).astype(int))
        frames = [np.asarray(ds.images(c)[table[pos]]) for c in cameras]
    except (InputError, OSError, KeyError, ValueError, IndexError) as e:
        log.info("the index's dataset cannot be read (%s)", e)
        return None
    x = torch.cat([to_model_input(torch.from_numpy(np.ascontiguousarray(f)), spec.image_size,
                                  spec.mean, spec.std) for f in frames])
    return x, pos


def encoder_check_inputs(art, spec: EncoderSpec, cameras: list[str], count: int = 8) -> torch.Tensor | None:
    """Up to ``count`` of the index's own frames (every camera) as encoder input, or None when
    its dataset cannot be opened (the ONNX check then runs on random inputs)."""
    found = index_frames(art, spec, cameras, count)
    return None if found is None else found[0]


def export_policy(index_path: str | Path, out: str | Path,
                  options: Mapping[str, Any] | VinnOptions | None = None, *, overwrite: bool = False,
                  quantize: str | None = None, progress: ProgressFactory = null_progress,
                  command: str | None = None) -> dict[str, Any]:
    """Write a VINN bundle from an index directory; returns a summary. ``quantize="int8"``
    also writes an int8 encoder (module docstring), or fails with UsageError saying why."""
    index_path = Path(index_path)
    ExportConfig(index=str(index_path), quantize=quantize).validate()  # before any loading
    check_new_output(out, overwrite, [index_path])  # before loading anything
    art = load_index(index_path)
    index_k = int(art.manifest["config"]["k_ahead"])
    opts = resolve_options(options, index_k)
    backbone, spec, _ = load_encoder(art.encoder_dir)
    tables = {name: np.asarray(art.tables[name]) for name in TABLES + OPTIONAL_TABLES
              if name in art.tables}
    try:
        target = opts.target_source("command" in tables)
    except ValueError as e:
        raise UsageError(str(e), path=index_path) from None
    if opts.k_ahead != index_k:
        tables["next_row"] = next_rows(tables["episode"], opts.k_ahead)
    m = art.manifest
    source = {"index": {"path": str(index_path.resolve()),
                        "manifest_sha256": sha256_file(index_path / MANIFEST)},
              "encoder": {k: m["encoder"][k] for k in ("path", "manifest_sha256", "weights_sha256")},
              "dataset": m["dataset"]}
    cfg = ExportConfig(index=str(index_path), options=opts, quantize=quantize)
    int8 = None
    if quantize == "int8":
        found = index_frames(art, spec, list(m["cameras"]), INT8_FRAMES)
        if found is None:
            raise UsageError("`quantize` int8 calibrates and checks on the index's own frames, but "
                             "its dataset cannot be read; restore it or export without `quantize`",
                             path=m["dataset"]["path"])
        int8 = Int8Request(frames=found[0].numpy(), rows=found[1])
    with progress("exporting policy", total=1, unit="bundle") as task:
        try:
            with atomic_directory(out, overwrite, inputs=[index_path, art.encoder_dir]) as tmp:
                manifest = write_vinn_bundle(
                    tmp, backbone=backbone, spec=spec, cameras=list(m["cameras"]),
                    camera_preprocess=preprocess_table(m["camera_preprocess"]), faiss_index=art.faiss_index(),
                    tables=tables, options=opts, joint_names=art.joint_names, rate_hz=float(m["hz"]),
                    source=source, config=dataclasses.asdict(cfg), command=command,
                    check_inputs=encoder_check_inputs(art, spec, list(m["cameras"])), int8=int8)
        except OnnxExportError as e:
            if int8 is None:
                raise
            raise UsageError(f"`quantize` int8: {e}") from None
        task.advance(1)
    size = sum(p.stat().st_size for p in Path(out).rglob("*") if p.is_file())
    log.info("exported %s (%d frames, %s index)", out, art.num_rows, m["index"]["type"])
    int8_check = {k: v for k, v in manifest["encoder"].items() if k.startswith("int8_")}
    return {"path": str(out), "type": "vinn", "rows": art.num_rows, "cameras": list(m["cameras"]),
            "options": dataclasses.asdict(opts), "index_type": m["index"]["type"],
            "target": target,
            "quantize": quantize, **({"int8_check": int8_check} if int8_check else {}),
            "size_bytes": size, "files": manifest["files"]}
