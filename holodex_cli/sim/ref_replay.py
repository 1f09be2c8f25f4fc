"""The ``replay`` reference: one training demo's trajectory played back open loop, blind.

Each episode picks one demo of the dataset at random, seeded by the episode alone
(``SeedSequence([seed, episode, REPLAY_STREAM])``: the same demo for the same episode whatever
else runs, and none of the episode's own streams is consumed), and plays its joint trajectory
back on the demo's own clock: at control tick ``i`` (time ``t = i / rate``) the target is the
demo's joint vector at ``t + 1/rate`` (linear interpolation between the stored 5 Hz rows, on
their timestamps, so frames dropped by ``--min-motion`` do not speed the replay up), held at
its last row once the demo ends. The policy sees neither images nor the state (except to turn
the target into the loop's relative action), so it shows what a task gives to a hand that does
not look.

What is replayed: the dataset's **commanded** joint targets (``commands.bin``) when it stores
them (``holodex ingest`` auto-detects the rig's ``/allegro_hand/commanded_joint_states``, or
``--command TOPIC``), else the **measured** joint states, which lag the commands by the PD
loop's response (``source`` in ``explain()`` says which).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from holodex_cli.sim.references import open_demos

REPLAY_STREAM = 0x7265706C  # "repl": the replay reference's own seed stream


class ReplayPolicy:
    """Blind open-loop playback of a seeded random training demo (see the module docstring)."""

    def __init__(self, demos, *, seed: int = 0):
        ds = open_demos(demos)
        self.dataset_path = str(ds.path)
        self.name = f"replay:{ds.path}"
        self.cameras: list[str] = []  # blind: the loop renders nothing for it
        self.camera_shapes: dict[str, tuple[int, int]] = {}
        self.joint_names = list(ds.joint_names)
        self.rate_hz = float(ds.hz)
        commands = ds.commands
        self.source = "commands" if commands is not None else "states"
        table = np.asarray(commands if commands is not None else ds.states, dtype=np.float64)
        stamps = np.asarray(ds.timestamps, dtype=np.int64)
        self.demos: list[tuple[str, np.ndarray, np.ndarray]] = []  # name, times (s), targets
        for ep in ds.episodes:
            rows = slice(ep.start, ep.stop)
            times = (stamps[rows] - stamps[ep.start]).astype(np.float64) * 1e-9
            self.demos.append((ep.name, times, table[rows]))
        self._rng = np.random.default_rng(seed)  # outside the sim: a new demo per reset
        self._demo = 0
        self._tick = 0

    def attach_sim(self, world, task, start) -> None:
        self.choose(self.episode_demo(start.seed, start.index))

    def episode_demo(self, seed: int, episode: int) -> int:
        """The demo that episode ``episode`` of a run seeded ``seed`` replays."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(episode), REPLAY_STREAM]))
        return int(rng.integers(len(self.demos)))

    def choose(self, demo: int) -> None:
        """Replay demo number ``demo`` (its position in the dataset) from its start."""
        if not 0 <= demo < len(self.demos):
            raise ValueError(f"demo {demo} out of range 0..{len(self.demos) - 1}")
        self._demo, self._tick = int(demo), 0

    def reset(self) -> None:
        self.choose(int(self._rng.integers(len(self.demos))))

    def target(self, t: float) -> np.ndarray:
        """The chosen demo's joint vector at ``t`` s after its first row (held at the end)."""
        _, times, table = self.demos[self._demo]
        if len(times) == 1 or t >= times[-1]:
            return table[-1].copy()
        return np.array([np.interp(t, times, table[:, j]) for j in range(table.shape[1])])

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray) -> np.ndarray:
        t = (self._tick + 1) / self.rate_hz
        self._tick += 1
        return self.target(t) - np.asarray(state, dtype=np.float64)

    def explain(self) -> list[dict[str, Any]]:
        name, times, _ = self.demos[self._demo]
        return [{"policy": "replay", "demo": self._demo, "episode": name, "source": self.source,
                 "t": round(self._tick / self.rate_hz, 3), "demo_length_s": round(float(times[-1]), 3),
                 "dataset": self.dataset_path}]
