"""Training checkpoints: everything needed to continue a run bit-for-bit.

A checkpoint is one ``step_NNNNNNNN.pt`` file in the run's checkpoint directory (``OUT.ckpt/``
next to the encoder output) holding the method (backbone, heads, EMA/momentum target), the
optimiser and grad-scaler state, RNG states, the step, the curve so far and the config
fingerprint that ``--resume`` checks. Files are written atomically; the newest two are kept.

Checkpoints hold only tensors and plain containers, and are read with
``torch.load(..., weights_only=True)``, which cannot run code from the file: numpy arrays and
scalars (the numpy RNG state, curve values) are stored as tagged bytes and rebuilt on load.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch

from holodex_cli.artifacts import atomic_file
from holodex_cli.errors import InputError, UsageError

log = logging.getLogger(__name__)
FORMAT = 2  # 2: weights_only-loadable (1 pickled numpy objects)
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


_ARRAY, _SCALAR = "__holodex_ndarray__", "__holodex_npscalar__"


def to_plain(obj: Any) -> Any:
    """Tensors and plain containers only: numpy arrays/scalars become tagged bytes."""
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {_ARRAY: a.tobytes(), "dtype": a.dtype.str, "shape": list(a.shape)}
    if isinstance(obj, np.generic):
        return {_SCALAR: obj.tobytes(), "dtype": obj.dtype.str}
    if isinstance(obj, dict):
        return type(obj)((k, to_plain(v)) for k, v in obj.items())
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_plain(v) for v in obj)
    return obj


def from_plain(obj: Any) -> Any:
    """Inverse of ``to_plain``."""
    if isinstance(obj, dict):
        if _ARRAY in obj:
            return np.frombuffer(obj[_ARRAY], np.dtype(obj["dtype"])).reshape(obj["shape"]).copy()
        if _SCALAR in obj:
            return np.frombuffer(obj[_SCALAR], np.dtype(obj["dtype"]))[0]
        return type(obj)((k, from_plain(v)) for k, v in obj.items())
    if isinstance(obj, (list, tuple)):
        return type(obj)(from_plain(v) for v in obj)
    return obj


def check_same_run(mine: dict[str, Any], theirs: dict[str, Any], path: Any) -> None:
    """UsageError naming what differs when a ``--resume`` would continue another run's checkpoint
    (``mine`` / ``theirs``: the fields that decide the result, e.g. a config's fingerprint)."""
    diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
    if diff:
        shown = ", ".join(f"{k}: {theirs.get(k)!r} -> {mine.get(k)!r}" for k in diff[:4])
        raise UsageError(f"`resume`: options differ from the checkpointed run ({shown}); "
                         "use the same options or delete the checkpoint directory", path=path)


def resume_from(directory: Path, mine: dict[str, Any]) -> dict[str, Any] | None:
    """The newest checkpoint in ``directory`` for a ``--resume``, checked to be this run's
    (``mine``: its fingerprint); None, with a warning, when there is none yet."""
    found = load_latest(directory)
    if found is None:
        log.warning("`resume`: no checkpoint in %s; starting from scratch", directory)
        return None
    check_same_run(mine, found["config"], found["path"])
    return found


def save_checkpoint(directory: Path, step: int, payload: dict[str, Any], keep: int = 2) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"step_{step:08d}.pt"
    with atomic_file(path) as f:
        torch.save(to_plain({"format": FORMAT, "step": step, **payload}), f)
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
    try:  # weights_only: tensors and plain containers; nothing in the file can run code
        ckpt = from_plain(torch.load(path, map_location="cpu", weights_only=True))
    except pickle.UnpicklingError as e:
        raise InputError(f"checkpoint holds objects other than tensors and plain data (written by "
                         f"an older holodex, or crafted), which are not loaded because unpickling "
                         f"them could run code ({str(e).splitlines()[0][:160]}); delete "
                         f"{path.parent} to train from scratch", path=path) from None
    except Exception as e:  # noqa: BLE001 - a damaged checkpoint is the user's input problem
        raise InputError(f"unreadable checkpoint ({e}); delete it to resume from the one "
                         "before", path=path) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        got = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise InputError(f"checkpoint format {got} is not {FORMAT}; delete {path.parent} to "
                         "train from scratch", path=path)
    ckpt["path"] = str(path)
    return ckpt
