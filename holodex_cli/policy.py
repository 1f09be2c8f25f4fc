"""The policy interface every consumer (sim scoring, ``holodex act``, a robot) programs against.

``holodex_cli.runtime.Policy`` (VINN and BC bundles) implements it; the sim's scripted teacher
and random policy do too. Imports nothing heavy.
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class PolicyLike(Protocol):
    cameras: list[str]  # names of the camera images ``act`` needs, e.g. ["cam_1"]
    camera_shapes: dict[str, tuple[int, int]]  # raw (height, width) expected per camera
    joint_names: list[str]  # order of the state vector ``act`` takes and returns
    rate_hz: float  # the rate the policy was made for (the dataset's --hz)

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray) -> np.ndarray:
        """Images (camera -> HxWx3 uint8 RGB) and the current joint state -> joint-space action.

        The robot then moves towards ``state + action``, reaching it at the end of the tick
        (``1 / rate_hz`` s; the sim interpolates the target linearly over the tick).
        """

    def reset(self) -> None:
        """Forget per-episode memory (e.g. the recency buffer) before a new episode."""

    def explain(self) -> list[dict[str, Any]]:
        """What the last action was based on (e.g. neighbours), for debugging."""
