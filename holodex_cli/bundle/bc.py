"""Export a trained BC / BC-Rep model as a policy bundle (``policy.type`` "bc").

Same bundle format as VINN (``holodex_cli.bundle.format``): the encoder as ONNX and as its
bare state dict (plus a ``torch.export`` program for other tools), the preprocessing, joint
names and rate, sha256 of every file; the BC part is the head as ONNX (``bc/head.onnx``, what
the ONNX backend runs) and as its bare state dict, which the torch backend loads (tensors
only) into the head it rebuilds from ``bc`` in the manifest, and the head as a
``torch.export`` program for other tools (``holodex_cli.runtime.bc``). Both ONNX graphs are
checked against torch with ONNX Runtime at export. ``holodex act`` and
``holodex sim eval`` load it through ``holodex_cli.runtime.Policy`` like any other bundle.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any, Mapping

import torch

from holodex_cli.artefact_kinds import POLICY
from holodex_cli.artifacts import hash_tree, provenance, seal_manifest
from holodex_cli.camera_preprocess import CameraPreprocess, preprocess_dicts
from holodex_cli.bundle.encoder import MAX_BATCH, encoder_manifest, write_encoder
from holodex_cli.bundle.format import HEAD_ONNX, HEAD_PROGRAM, HEAD_STATE
from holodex_cli.bundle.onnx_export import OnnxExportError, export_onnx
from holodex_cli.models.bc import BCHead, BCModel

log = logging.getLogger(__name__)


def export_head_program(head: BCHead, input_dim: int, state_dim: int, path: Path) -> None:
    """torch.export the head with a dynamic batch; check it against eager."""
    gen = torch.Generator().manual_seed(0)
    example = (torch.randn(2, input_dim, generator=gen), torch.randn(2, state_dim, generator=gen))
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    with torch.no_grad():
        program = torch.export.export(head.eval(), example,
                                      dynamic_shapes=({0: batch}, {0: batch}))
        torch.export.save(program, str(path))
        # checked in memory: the file just written is never loaded (torch.export.load unpickles)
        want, got = head(*example), program.module()(*example)
    err = float((want - got).abs().max())
    if not err <= 1e-4 * (float(want.abs().max()) + 1e-6):
        raise RuntimeError(f"the exported BC head differs from eager by {err:.3g}")


def _head_onnx_fields(head: BCHead, input_dim: int, state_dim: int, path: Path) -> dict[str, Any]:
    """Manifest ``bc`` fields: the head's ONNX file and its check, or why there is none."""
    gen = torch.Generator().manual_seed(1)
    inputs = (torch.randn(4, input_dim, generator=gen), torch.randn(4, state_dim, generator=gen))
    try:
        check = export_onnx(head, inputs, path, input_names=["features", "state"],
                            output_name="action", what="BC head")
    except OnnxExportError as e:
        log.warning("%s; the bundle gets no ONNX head and loads with the torch backend", e)
        return {"onnx_error": str(e)}
    return {"onnx": HEAD_ONNX, "onnx_max_abs_error": check["onnx_max_abs_error"]}


def write_bc_bundle(directory: str | Path, model: BCModel, *,
                    camera_preprocess: Mapping[str, CameraPreprocess],
                    joint_names: list[str], rate_hz: float, k_ahead: int,
                    source: dict[str, Any] | None = None, command: str | None = None
                    ) -> dict[str, Any]:
    """Write a BC bundle into ``directory`` (which the caller makes atomic)."""
    directory = Path(directory)
    net = model.net.eval()
    _, enc_onnx = write_encoder(directory, net.encoder, model.image_size)
    (directory / "bc").mkdir(exist_ok=True)
    head = BCHead(net)
    input_dim = net.feature_dim * net.num_cameras
    export_head_program(head, input_dim, net.state_dim, directory / HEAD_PROGRAM)
    head_onnx = _head_onnx_fields(head, input_dim, net.state_dim, directory / HEAD_ONNX)
    torch.save({k: v.detach().cpu().clone() for k, v in head.state_dict().items()},
               directory / HEAD_STATE)
    variant = "bc-rep" if model.frozen_encoder else "bc"
    manifest = POLICY.write_manifest(
        directory,
        policy={"type": "bc", "options": {"variant": variant, "use_state": net.use_state}},
        encoder=encoder_manifest(arch=model.arch, feature_dim=net.feature_dim,
                                 image_size=model.image_size, mean=model.mean, std=model.std,
                                 algo=model.encoder_algo, input_stage=model.input_stage,
                                 **enc_onnx),
        preprocess={"cameras": list(model.cameras), "camera_preprocess": preprocess_dicts(camera_preprocess),
                    "channel_order": "RGB"},
        joint_names=list(joint_names),
        rate_hz=float(rate_hz),
        bc={"head_state": HEAD_STATE, "program": HEAD_PROGRAM, **head_onnx, "variant": variant,
            "input_dim": input_dim, "state_dim": net.state_dim, "use_state": net.use_state,
            "hidden_dim": int(model.config.hidden_dim), "num_layers": int(model.config.num_layers),
            "k_ahead": int(k_ahead), "frozen_encoder": model.frozen_encoder,
            "final_loss": model.curve[-1]["loss"] if model.curve else None},
        source=source or {},
        config=dataclasses.asdict(model.config),
        provenance=provenance(command),
        files=hash_tree(directory),
    )
    seal_manifest(directory)
    return manifest
