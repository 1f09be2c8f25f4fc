"""Test helper: write a trained BC model as a bundle, preprocessing and joints from its dataset
(what the ablation stage does in place, through ``write_bc_bundle``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from holodex_cli.artifacts import atomic_directory
from holodex_cli.bundle.bc import write_bc_bundle
from holodex_cli.models.bc import BCModel
from holodex_cli.models.encoder_store import camera_preprocess_from_dataset


def export_bc(model: BCModel, dataset: Any, out: str | Path, *, overwrite: bool = False,
              source: dict[str, Any] | None = None, command: str | None = None) -> dict[str, Any]:
    """Write ``model`` as a bundle at ``out`` (atomic); preprocessing and joints from ``dataset``."""
    with atomic_directory(out, overwrite, inputs=[getattr(dataset, "path", None)]) as tmp:
        manifest = write_bc_bundle(
            tmp, model, camera_preprocess=camera_preprocess_from_dataset(dataset, model.cameras),
            joint_names=list(dataset.joint_names), rate_hz=float(dataset.hz),
            k_ahead=int(dataset.skip), source=source, command=command)
    return {"path": str(out), "type": "bc", "variant": manifest["bc"]["variant"],
            "cameras": list(model.cameras), "files": manifest["files"]}
