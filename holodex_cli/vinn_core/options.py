"""The VINN policy's options (the rule ``vinn_core.retrieval`` and ``vinn_core.vinn`` carry out).

Standard library only (no numpy, no FAISS): the ablation's sweep config and the commands' help
texts take their defaults from here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from numbers import Integral
from typing import Any

WEIGHTINGS = ("softmax", "uniform", "nearest")
ACTION_MODES = ("current", "relative")
# What the action moves towards: the neighbour's commanded joint targets or its measured state.
# auto = the commanded targets where the index has them (the dataset recorded a command topic).
TARGETS = ("auto", "command", "state")


@dataclass
class VinnOptions:
    """The VINN policy's options; set at export, overridable at load.

    The defaults are Holo-Dex's deployed rule: the single nearest frame that is not among the
    last picks (Holo-Dex skipped 10; here 40, with the movable-frame filter of ``min_step``). Measured in the rig (``bench/vinn_closed_loop.py``, docs/results.md), VINN's own
    k = 5 softmax average stalls: neighbours from different phases of the demos average to a
    small action, the hand barely moves, the image stays the same and so do the neighbours.
    """

    k: int = 1
    weighting: str = "nearest"  # softmax (VINN) | uniform | nearest
    temperature: float = 1.0  # softmax temperature T, in embedding-distance units
    mode: str = "current"  # current: sum w s_{t*+k} - s_t; relative: sum w (s_{t*+k} - s_{t*})
    k_ahead: int | None = None  # steps ahead in the neighbour's episode; None = dataset skip
    # recency buffer size B (Holo-Dex used 10); 0 = off. 40 with min_step 0.1 and frame-skip 1
    # beat 20 with frame-skip 2 summed over rotate, can-spin and spin (development seeds; README
    # "Results"), most on the palm-up tasks
    buffer: int = 40
    # λ of the state term (T-Dex): the ranking distance is |e - e_i| + λ |s - s_i|; 0 = images
    # only. 3 is an option, not the default: with the held goal, over three encoder training seeds
    # on the development seeds (docs/results.md), +15 / +24 of 300 on rotate (training / unseen)
    # but -9 / +12 on can-spin, trading can-spin's training objects away
    state_weight: float = 0.0
    candidates: int | None = None  # fetched from FAISS before re-ranking (state term only)
    # L2 in state units (rad for joints). Frames whose own demo never gets this far from the
    # current state again are passed over (the still tail after a demo finished: picked, they
    # stall the hand for good), and the target moves on in the neighbour's demo until it is this
    # far (Holo-Dex's dynamic k). 0 = off. 0.1 measured in the rig (docs/results.md).
    min_step: float = 0.1
    # follow the chosen demo for this many ticks before the next query; 0 = query every tick
    follow: int = 0
    # s_{t*+k} in the rule is the neighbour's commanded joint target at that frame (command) or
    # its measured joint state (state). Pressing on an object, the measured state stops at the
    # surface while the teacher's command went on into it (the squeeze): a policy that moves
    # to measured states presses less hard than the teacher did. auto = command where the
    # index has the commanded targets, else state. Measured in the rig (docs/results.md).
    target: str = "auto"

    def validate(self) -> "VinnOptions":
        """Raise ValueError naming the bad option; returns self."""
        def need(ok: bool, message: str) -> None:
            if not ok:
                raise ValueError(message)

        need(isinstance(self.k, Integral) and self.k >= 1, f"`k` must be an integer >= 1, got {self.k!r}")
        need(self.weighting in WEIGHTINGS,
             f"unknown `weighting` {self.weighting!r}; choose one of {', '.join(WEIGHTINGS)}")
        need(math.isfinite(self.temperature) and self.temperature > 0,
             f"`temperature` must be > 0, got {self.temperature!r}")
        need(self.mode in ACTION_MODES, f"unknown `mode` {self.mode!r}; choose one of {', '.join(ACTION_MODES)}")
        need(self.k_ahead is None or (isinstance(self.k_ahead, Integral) and self.k_ahead >= 0),
             f"`k_ahead` must be an integer >= 0, got {self.k_ahead!r}")
        need(isinstance(self.buffer, Integral) and self.buffer >= 0,
             f"`buffer` must be an integer >= 0, got {self.buffer!r}")
        need(math.isfinite(self.state_weight) and self.state_weight >= 0,
             f"`state_weight` must be >= 0, got {self.state_weight!r}")
        need(math.isfinite(self.min_step) and self.min_step >= 0,
             f"`min_step` must be >= 0, got {self.min_step!r}")
        need(isinstance(self.follow, Integral) and self.follow >= 0,
             f"`follow` must be an integer >= 0, got {self.follow!r}")
        need(self.target in TARGETS,
             f"unknown `target` {self.target!r}; choose one of {', '.join(TARGETS)}")
        need(self.candidates is None or (isinstance(self.candidates, Integral) and self.candidates >= 1),
             f"`candidates` must be an integer >= 1, got {self.candidates!r}")
        return self

    def target_source(self, has_commands: bool) -> str:
        """What ``s_{t*+k}`` is read from, "command" or "state", for demos that do or do not
        carry commanded targets; ValueError when ``target`` asks for commands that are not there."""
        if self.target == "command" and not has_commands:
            raise ValueError("`target` command needs the commanded joint targets, and these demos "
                             "have none (their dataset was ingested without a command topic); use "
                             "`target` state or auto")
        return "command" if self.target != "state" and has_commands else "state"

    def replace(self, **changes: Any) -> "VinnOptions":
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown VINN option(s) {', '.join(unknown)}; options: {', '.join(sorted(names))}")
        return dataclasses.replace(self, **changes).validate()

    def fetch_count(self) -> int:
        base = self.k + self.buffer
        if self.state_weight > 0 or self.min_step > 0:
            return max(base, self.candidates or max(64, 4 * base))
        return base
