"""Training curves as TensorBoard event files, written while a run trains (``tensorboard``).

The events go to ``OUT.ckpt/tensorboard/`` during the run, so ``tensorboard --logdir
OUT.ckpt/tensorboard`` shows it live, and are copied into the output (``OUT/tensorboard/``) when
it is written; a resumed run appends a new event file beside the earlier ones, which TensorBoard
reads as one run. The writer is torch's (``torch.utils.tensorboard``), which needs the
``tensorboard`` package (the ``logs`` extra). ``curve.json`` holds the same figures either way.
"""

from __future__ import annotations

import shutil
from pathlib import Path

LOG_DIR = "tensorboard"


class TrainLog:
    """Scalars by global step; a no-op when ``directory`` is None (logging off, or not rank 0)."""

    def __init__(self, directory: str | Path | None):
        self.directory = Path(directory) if directory is not None else None
        self._writer = None
        if self.directory is not None:
            from torch.utils.tensorboard import SummaryWriter  # needs tensorboard: the logs extra

            self._writer = SummaryWriter(log_dir=str(self.directory))

    def scalars(self, step: int, prefix: str, **values: float | None) -> None:
        if self._writer is None:
            return
        for name, value in values.items():
            if value is not None:
                self._writer.add_scalar(f"{prefix}/{name}", float(value), int(step))
        self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def copy_into(self, out: str | Path) -> None:
        """The event files into ``out/tensorboard/`` (an output being written)."""
        self.close()
        if self.directory is not None and self.directory.is_dir():
            shutil.copytree(self.directory, Path(out) / LOG_DIR, dirs_exist_ok=True)
