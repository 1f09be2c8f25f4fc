"""The encoder's part of a bundle, the same for every policy type.

The encoder goes in three times: as an ONNX graph (what the runtime's ONNX backend runs, no
torch needed; checked against torch with ONNX Runtime, ``holodex_cli.bundle.onnx_export``), as
the bare state dict + arch name (what its torch backend loads) and as a ``torch.export``
program (for other tools).
"""

from __future__ import annotations

import copy
import logging
from pathlib import Path
from typing import Any, Sequence

import torch
from torch import nn

from holodex_cli.bundle import format as fmt
from holodex_cli.bundle.onnx_export import encoder_onnx_fields

log = logging.getLogger(__name__)
MAX_BATCH = 65536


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
        # checked in memory: the file just written is never loaded (torch.export.load unpickles)
        module = program.module().to(memory_format=torch.channels_last)
        want = backbone(example)
        got = module(example.contiguous(memory_format=torch.channels_last))
    err = float((want - got).abs().max())
    scale = float(want.abs().max()) + 1e-6
    if not err <= 1e-4 * scale:
        raise RuntimeError(f"the exported encoder differs from eager by {err:.3g} (scale {scale:.3g})")
    return {"memory_format": "channels_last", "batchnorm_folded": folded, "max_abs_error": err}


def write_encoder(directory: Path, backbone: nn.Module, image_size: int,
                  check_inputs: torch.Tensor | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Write the encoder's three files into ``directory``; returns (the program's check, the
    manifest's ONNX fields)."""
    (directory / "encoder").mkdir(parents=True, exist_ok=True)
    program = export_encoder_program(backbone, image_size, directory / fmt.ENCODER_PROGRAM)
    onnx = encoder_onnx_fields(backbone, image_size, directory / fmt.ENCODER_ONNX, check_inputs)
    torch.save({k: v.detach().cpu().clone() for k, v in backbone.state_dict().items()},
               directory / fmt.ENCODER_STATE)
    return program, onnx


def encoder_manifest(*, arch: str, feature_dim: int, image_size: int, mean: Sequence[float],
                     std: Sequence[float], algo: Any, input_stage: str = "rgb",
                     **extra: Any) -> dict[str, Any]:
    """The manifest's ``encoder`` section (``input_stage``: run inside the network, so the ONNX
    graph has it; the torch runtime rebuilds it from this name)."""
    return {"program": fmt.ENCODER_PROGRAM, "state_dict": fmt.ENCODER_STATE, "arch": arch,
            "input_stage": input_stage, "feature_dim": feature_dim, "image_size": image_size,
            "mean": list(mean), "std": list(std), "channel_order": "RGB",
            "algo": algo, "input": "float32 (N, 3, S, S), RGB, (x/255 - mean) / std",
            "torch_version": torch.__version__, **extra}
