"""Validation during encoder training: VINN's offline action error on held-out episodes.

Every training frame (all cameras) is embedded as the neighbour database, every held-out frame
is a query; with several cameras a row's embedding is the concatenation of its cameras'
features (camera order as configured). See :mod:`holodex_cli.vinn_core.offline`.

The headline figure is the report's measure (``holodex_cli.vinn_core.metrics``): the held-out
action MSE z-scored per joint with the training actions' std, VINN's offline protocol (the
neighbours' own actions ``s[t*+k] - s[t*]``, mode "relative"), so the mean-action predictor
scores about 1.0 and the per-epoch line reads on the same scale as ``holodex report``. The
deployed rule (``s[t*+k] - s[t]``, mode "current", which also counts how far the neighbours'
states are from the query's) is kept beside it when ``val_mode`` asks for it; it is on another
scale (tens where the report's measure is about 1) and is not the headline.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from holodex_cli.vinn_core.offline import OfflineResult, local_next, offline_eval
from holodex_cli.models.embed import embed

REPORT_MODE = "relative"  # the offline protocol holodex report scores (ablation offline_mode)
MEASURE = ("held-out action MSE, z-scored per joint by the training actions' std (the report's "
           "measure: mean-action predictor ~1.0), VINN offline protocol s[t*+k]-s[t*]")


@dataclass
class Validation:
    report: OfflineResult  # the report's measure (mode "relative"): the headline
    deployed: OfflineResult | None = None  # the configured other mode (e.g. "current"), if any

    def at(self, k: int) -> float:
        return self.report.at(k)

    @property
    def mean_action_mse(self) -> float:
        return self.report.mean_action_mse

    def to_dict(self) -> dict:
        out = {**self.report.to_dict(), "measure": MEASURE}
        if self.deployed is not None:
            out["deployed_rule"] = self.deployed.to_dict()
        return out


class Validator:
    def __init__(self, dataset, num_cameras: int, train_rows: np.ndarray, val_rows: np.ndarray,
                 train_frames: torch.Tensor, val_frames: torch.Tensor, *, ks: list[int],
                 weighting: str = "softmax", temperature: float = 1.0, mode: str = "current",
                 batch_size: int = 256,
                 threads: int | None = None):
        states = np.asarray(dataset.states, dtype=np.float64)
        nxt = np.asarray(dataset.next_indices())
        self.train_states, self.val_states = states[train_rows], states[val_rows]
        self.train_next = local_next(train_rows, nxt)
        self.val_next = local_next(val_rows, nxt)
        self.num_cameras = num_cameras
        self.train_frames, self.val_frames = train_frames, val_frames
        self.ks, self.weighting, self.temperature, self.mode = ks, weighting, temperature, mode
        self.batch_size, self.threads = batch_size, threads

    def _rows(self, backbone: nn.Module, spec, frames: torch.Tensor, device, precision: str,
              channels_last: bool) -> np.ndarray:
        feats = embed(backbone, spec, frames, self.batch_size, device, precision=precision,
                      channels_last=channels_last)
        c = self.num_cameras
        per_cam = feats.reshape(c, -1, feats.shape[1])  # camera-major, see models.frames
        return np.concatenate(list(per_cam), axis=1)

    def _eval(self, train: np.ndarray, val: np.ndarray, mode: str) -> OfflineResult:
        return offline_eval(train, self.train_states, self.train_next, val, self.val_states,
                            self.val_next, ks=self.ks, weighting=self.weighting,
                            temperature=self.temperature, mode=mode, threads=self.threads)

    def __call__(self, backbone: nn.Module, spec, device, precision: str = "fp32",
                 channels_last: bool = False) -> Validation:
        train = self._rows(backbone, spec, self.train_frames, device, precision, channels_last)
        val = self._rows(backbone, spec, self.val_frames, device, precision, channels_last)
        report = self._eval(train, val, REPORT_MODE)
        deployed = self._eval(train, val, self.mode) if self.mode != REPORT_MODE else None
        return Validation(report, deployed)
