"""Training checkpoints: everything needed to continue a run bit-for-bit.

A checkpoint is one ``step_NNNNNNNN.pt`` file in the run's checkpoint directory (``OUT.ckpt/``
next to the encoder output) holding the method (backbone, heads, EMA/momentum target), the
optimiser and grad-scaler state, RNG states, the step, the curve so far and the config
fingerprint that ``--resume`` checks. Files are written atomically; the newest two are kept.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from holodex_cli.artifacts import atomic_file
from holodex_cli.errors import InputError

FORMAT = 1
_NAME = re.compile(r"^step_(\d{8})\.pt$")


def checkpoint_dir(out: str | os.PathLike) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".ckpt")


def rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(directory: Path, step: int, payload: dict[str, Any], keep: int = 2) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"step_{step:08d}.pt"
    with atomic_file(path) as f:
        torch.save({"format": FORMAT, "step": step, **payload}, f)
    for old in list_checkpoints(directory)[:-keep]:
        with contextlib.suppress(FileNotFoundError):
            old.unlink()
    return path


def list_checkpoints(directory: Path) -> list[Path]:
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if _NAME.match(p.name))


def load_latest(directory: Path) -> dict[str, Any] | None:
    found = list_checkpoints(directory)
    if not found:
        return None
    path = found[-1]
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - a damaged checkpoint is the user's input problem
        raise InputError(f"unreadable checkpoint ({e}); delete it to resume from the one "
                         "before", path=path) from None
    if ckpt.get("format") != FORMAT:
        raise InputError(f"checkpoint format {ckpt.get('format')} is not {FORMAT}", path=path)
    ckpt["path"] = str(path)
    return ckpt
