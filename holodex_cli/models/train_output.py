"""Writing a trained encoder: bare backbone weights, spec, config, curve, validation, provenance."""

from __future__ import annotations

import copy
import csv
import dataclasses
from pathlib import Path
from typing import Any, Callable

import torch
from torch import nn

from holodex_cli.artifacts import atomic_directory, provenance, write_json
from holodex_cli.models.encoder_store import EncoderSpec, save_encoder

CURVE_FIELDS = ["step", "epoch", "loss", "lr", "images_per_s", "val_mse", "baseline_val_mse",
                "mean_action_mse"]


def curve_table(train_rows: list[dict], validation: list[dict]) -> list[dict]:
    """Training rows with the validation figures merged in at the steps they were taken."""
    by_step = {v["step"]: v for v in validation}
    rows = []
    for r in train_rows:
        row = {k: r.get(k, "") for k in CURVE_FIELDS}
        v = by_step.get(r["step"])
        if v is not None:
            row.update(val_mse=v["mse_at_k"], baseline_val_mse=v["baseline_mse_at_k"],
                       mean_action_mse=v["mean_action_mse"])
        rows.append(row)
    return rows


def write_curve(directory: Path, train_rows: list[dict], validation: list[dict],
                baseline: dict | None) -> None:
    with open(directory / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        w.writeheader()
        w.writerows(curve_table(train_rows, validation))
    write_json(directory / "curve.json", {"train": train_rows, "validation": validation,
                                          "baseline": baseline})


def bare_backbone(backbone: nn.Module) -> nn.Module:
    """A CPU, contiguous-format copy of the backbone (its state dict has no wrapper prefixes)."""
    bb = copy.deepcopy(backbone).to("cpu")
    return bb.to(memory_format=torch.contiguous_format)


def write_encoder(out: str | Path, overwrite: bool, backbone: nn.Module, spec: EncoderSpec,
                  config: Any, *, method: dict, training: dict, validation: dict,
                  train_rows: list[dict], val_rows: list[dict], baseline: dict | None,
                  command: str | None, inputs: dict[str, str],
                  before_seal: Callable[[Path], None] | None = None) -> dict[str, Any]:
    """``before_seal``: called with the output being written (e.g. to copy the event files in)."""
    # out may not be, contain or lie inside an input (the dataset, --pretrained): exit 3
    with atomic_directory(out, overwrite=overwrite, inputs=list(inputs.values())) as tmp:
        write_curve(tmp, train_rows, val_rows, baseline)
        if before_seal is not None:
            before_seal(Path(tmp))
        return save_encoder(tmp, bare_backbone(backbone), spec,
                            config=dataclasses.asdict(config), method=method, training=training,
                            validation=validation,
                            provenance=provenance(command, inputs=inputs))
