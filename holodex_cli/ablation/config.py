"""The sweep's configuration: grid axes, the protocol that fixes every cell's value, parsing.

Grid axes (algorithms, policies, dataset sizes, number of seeds) say which cells to run; a
rerun may extend them and reuse the cells already on disk. Everything else is *protocol* (how
a cell is computed: split, backbone, steps, k values, sim episodes); a sweep directory holds
cells of one protocol only, checked by its fingerprint.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Sequence

from holodex_cli.errors import UsageError
from holodex_cli.models.ssl import METHODS, encoder_algos, method_class, method_names
from holodex_cli.peers.config import PEER_POLICIES
from holodex_cli.vinn_core.options import ACTION_MODES, VinnOptions

SSL_ALGOS = tuple(method_names())  # the SSL registry's methods, in its order
# what `algos` accepts: the SSL methods and "random" (the untrained encoder; the reference group
# scores it for every seed whatever `algos` says, and naming it also saves that encoder)
ENCODER_ALGOS = tuple(encoder_algos())
POLICIES = ("vinn", "bc", "bc-rep")  # the default grid
# LeRobot's ACT and Diffusion Policy (holodex_cli.peers; need the lerobot extra), on request
PEERS = PEER_POLICIES
GRID_FIELDS = ("algos", "policies", "demos", "seeds")
# Protocol fields added after sweeps were first written: left out of the protocol at their
# default, so a sweep written before them keeps its fingerprint and resumes.
LATER_FIELDS = {"peer_steps": 2000, "peer_batch_size": 8}
# Execution details that do not change a cell's numbers (not part of the fingerprint).
EXECUTION_FIELDS = ("device", "keep_policies", "neighbour_queries")

# Names that appear in cells besides the SSL algorithms and the requested policies.
RANDOM_ENCODER = "random"  # randomly initialised encoder (reference for VINN)
MEAN_POLICY = "mean"  # mean-action predictor (reference)
NO_ENCODER = "none"  # the mean predictor uses no encoder
SCRATCH = "scratch"  # end-to-end BC trains its own encoder
TEACHER = "teacher"  # the sim's scripted teacher (privileged state): the ceiling
RANDOM_POLICY = "random-policy"  # random actions: the floor
REPLAY = "replay"  # a random training demo played back open loop: does the task need to look?
STATE_NN = "state-nn"  # VINN on the joint state only: do the images add anything?
SIM_REFERENCES = (TEACHER, RANDOM_POLICY, REPLAY, STATE_NN)  # sim-only cells (demos 0)
SIM_CONTROLS = ("ramp", "step")  # sim.evaluate's ``ramp`` True / False


@dataclass
class SweepConfig:
    """Everything ``holodex ablate`` needs; saved in the sweep's manifest."""

    algos: list[str] = field(default_factory=lambda: list(SSL_ALGOS))
    policies: list[str] = field(default_factory=lambda: list(POLICIES))
    demos: list[int | str] = field(default_factory=lambda: [1, 2, 5, 10, "all"])
    seeds: int = 3  # seed values seed, seed+1, ...
    seed: int = 0
    k: list[int] = field(default_factory=lambda: [1, 3, 5, 10, 20])
    policy_k: int | None = None  # k of the VINN policy in tables and the sim (default: 1 or nearest)
    # the VINN policy scored in the sim: the deployed rule's defaults (VinnOptions')
    weighting: str = VinnOptions.weighting
    buffer: int = VinnOptions.buffer  # its recency buffer
    min_step: float = VinnOptions.min_step  # its movable-frame filter and dynamic k
    temperature: float = VinnOptions.temperature
    target: str = VinnOptions.target  # what its s_{t*+k} is: commanded target or measured state
    # how the sim's PD target follows each action: "ramp" (over the tick, sim eval's default) or
    # "step"; in the protocol, so a sweep scored on the stepped rig is not resumed on the other
    sim_control: str = "ramp"
    # offline VINN prediction: "relative" = weighted neighbours' own actions s_{t*+k} - s_{t*}
    # (VINN's offline protocol); "current" = sum w s_{t*+k} - s_t (the deployed rule)
    offline_mode: str = "relative"
    sim_mode: str = "current"  # action rule of the VINN policy scored in the sim
    val_episodes: int | None = None  # held out per seed (default: 20% of episodes, >= 1)
    cameras: list[str] | None = None  # default: every camera of the dataset (as train-encoder)
    backbone: str = "small-spatial"  # train-encoder's CPU defaults
    image_size: int = 64
    encoder_steps: int | None = 300
    encoder_epochs: float | None = None
    encoder_batch_size: int = 32
    encoder_options: dict[str, Any] = field(default_factory=dict)  # passed to train-encoder
    method_options: dict[str, dict[str, Any]] = field(default_factory=dict)  # algo -> its options
    bc_steps: int = 300
    bc_epochs: float | None = None
    bc_batch_size: int = 32
    bc_lr: float = 3e-4
    bc_use_state: bool = False
    peer_steps: int = 2000  # ACT / Diffusion Policy training steps per cell (train-policy's default)
    peer_batch_size: int = 8
    sim_task: str | None = None  # set from the dataset when it was recorded by the sim
    sim_episodes: int = 10
    sim_unseen: bool = True
    neighbour_queries: int = 4  # held-out frames kept for the report's neighbour strips
    keep_policies: bool = False  # keep every cell's policy bundle in SWEEP/policies/
    device: str = "cpu"

    def resolved_policy_k(self) -> int:
        if self.policy_k is not None:
            return int(self.policy_k)
        return 1 if 1 in self.k else min(self.k)

    def protocol(self) -> dict[str, Any]:
        """The fields that determine cell values (not the grid axes, not execution details)."""
        d = dataclasses.asdict(self)
        for name in GRID_FIELDS + EXECUTION_FIELDS:
            d.pop(name)
        d["policy_k"] = self.resolved_policy_k()
        for name, default in LATER_FIELDS.items():
            if d.get(name) == default:
                d.pop(name)
        return d

    def fingerprint(self) -> str:
        blob = json.dumps(self.protocol(), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SweepConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})

    def validate(self) -> "SweepConfig":
        """Check a config built in code the same way the CLI's parsers check options."""
        self.algos = parse_algos(self.algos)
        self.policies = parse_policies(self.policies)
        self.demos = parse_demos(self.demos)
        self.k = parse_ks(self.k)
        if self.seeds < 1:
            raise UsageError(f"`seeds` must be >= 1, got {self.seeds}")
        if self.val_episodes is not None and self.val_episodes < 1:
            raise UsageError(f"`val_episodes` must be >= 1 (held-out episodes are the test set), "
                             f"got {self.val_episodes}")
        if self.sim_episodes < 0:
            raise UsageError(f"`sim_episodes` must be >= 0, got {self.sim_episodes}")
        for name in ("peer_steps", "peer_batch_size"):
            if getattr(self, name) < 1:
                raise UsageError(f"`{name}` must be >= 1, got {getattr(self, name)}")
        peers = [p for p in self.policies if p in PEERS]
        if peers:
            import importlib.util

            if importlib.util.find_spec("lerobot") is None:
                from holodex_cli.io.lerobot import EXTRA

                raise UsageError(f"`policies` {', '.join(peers)} come from the optional lerobot package: "
                                 f"{EXTRA} (in a venv of its own: lerobot 0.4 pins torch < 2.11)")
        for name in ("offline_mode", "sim_mode"):
            if getattr(self, name) not in ACTION_MODES:
                raise UsageError(f"`{name}` must be one of {', '.join(ACTION_MODES)}, got "
                                 f"{getattr(self, name)!r}")
        if self.sim_control not in SIM_CONTROLS:
            raise UsageError(f"`sim_control` must be one of {', '.join(SIM_CONTROLS)}, got "
                             f"{self.sim_control!r}")
        if "augment" in self.encoder_options:  # before any encoder trains (the presets need torch)
            from holodex_cli.models.augment import preset

            preset(self.encoder_options["augment"])
        if "input_stage" in self.encoder_options:
            from holodex_cli.models.backbones import check_input_stage

            check_input_stage(self.encoder_options["input_stage"])
        try:  # the VINN rule scored in the sim: the rule's own checks
            VinnOptions(weighting=self.weighting, temperature=self.temperature,
                        buffer=self.buffer, min_step=self.min_step, target=self.target).validate()
        except ValueError as e:
            raise UsageError(str(e)) from None
        return self


def split_list(text: str | Sequence[Any]) -> list[str]:
    if isinstance(text, str):
        return [p.strip() for p in text.split(",") if p.strip()]
    return [str(p).strip() for p in text]


def _parse_choices(text: str | Sequence[str], allowed: Sequence[str], option: str,
                   noun: str) -> list[str]:
    """Comma list -> unique names in order, each one of ``allowed`` (UsageError otherwise)."""
    names = [n.lower() for n in split_list(text)]
    unknown = [n for n in names if n not in allowed]
    if unknown or not names:
        raise UsageError(f"unknown {noun} {', '.join(unknown) or '(none given)'} in "
                         f"{option}; choose from {', '.join(allowed)}")
    return list(dict.fromkeys(names))


def parse_algos(text: str | Sequence[str]) -> list[str]:
    return _parse_choices(text, ENCODER_ALGOS, "`algos`", "algorithm(s)")


def parse_policies(text: str | Sequence[str]) -> list[str]:
    return _parse_choices(text, POLICIES + PEERS, "`policies`", "policy(ies)")


def parse_demos(text: str | Sequence[Any]) -> list[int | str]:
    out: list[int | str] = []
    for p in split_list(text):
        if p.lower() == "all":
            out.append("all")
            continue
        try:
            v = int(p)
        except ValueError:
            raise UsageError(f"`demos` entry {p!r} is not a number or 'all'") from None
        if v < 1:
            raise UsageError(f"`demos` entries must be >= 1, got {v}")
        out.append(v)
    if not out:
        raise UsageError("`demos` is empty; give e.g. 1,2,5,10,all")
    return list(dict.fromkeys(out))


def parse_ks(text: str | Sequence[Any]) -> list[int]:
    try:
        ks = sorted({int(p) for p in split_list(text)})
    except ValueError:
        raise UsageError(f"`k` must be comma-separated integers, got {text!r}") from None
    if not ks or ks[0] < 1:
        raise UsageError(f"`k` values must be >= 1, got {text!r}")
    return ks


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"i/n"`` (0-based i, as array-job task ids usually are) -> (i, n)."""
    if text is None:
        return None
    try:
        i, n = (int(p) for p in text.split("/"))
    except ValueError:
        raise UsageError(f"`shard` must look like i/n (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise UsageError(f"`shard` {text}: need 0 <= i < n")
    return i, n


def head_options(algos: Sequence[str], dim: int) -> dict[str, dict[str, Any]]:
    """Projector/predictor widths of every method set to ``dim`` (cheap heads for quick sweeps;
    the paper defaults are 4096-8192 wide)."""
    return {algo: {k: int(dim) for k in method_class(algo).head_width_options()} for algo in algos
            if algo in METHODS}  # the untrained encoder has no heads
