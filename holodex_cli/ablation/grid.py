"""Cells of a sweep and the work groups they are computed in; deterministic sharding.

A *cell* is one measured point: (seed, encoder algorithm, policy, dataset size). Cells that
share expensive work form a *group*, and a group is the unit a shard takes, so each encoder is
trained in exactly one shard:

- ``encoder`` group per (seed, SSL algorithm): trains the encoder once, embeds every frame once,
  then VINN cells (all k from one search) and BC-Rep cells (heads on the cached features) for
  every dataset size;
- ``reference`` group per seed: a randomly initialised encoder's VINN cells, the mean-action
  predictor's cells and, with the sim, the scripted teacher and a random policy (demos 0);
- ``bc`` group per seed: end-to-end BC cells (one BC training per dataset size);
- ``peer`` group per (seed, LeRobot policy): ACT or Diffusion Policy cells (one training per
  dataset size), when ``policies`` names them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from holodex_cli.ablation.config import (MEAN_POLICY, NO_ENCODER, PEERS, RANDOM_ENCODER, SCRATCH,
                                         SIM_REFERENCES, SweepConfig)

# expensive kinds first, then algorithm before seed: round-robin then gives each shard the same
# mix of algorithms (seed first put every BYOL encoder of 2 seeds into shard 0 of 2)
GROUP_ORDER = {"encoder": 0, "peer": 1, "bc": 2, "reference": 3}


@dataclass(frozen=True)
class Cell:
    seed: int
    algo: str  # SSL method, "random", "scratch" (BC) or "none" (mean predictor)
    policy: str  # vinn | bc | bc-rep | act | diffusion | mean | a sim reference
    demos: int
    demos_label: str = ""  # "all" when it is every training episode

    @property
    def id(self) -> str:
        return f"s{self.seed}-{self.policy}-{self.algo}-d{self.demos}"


@dataclass
class Group:
    kind: str  # encoder | reference | bc | peer
    seed: int
    algo: str  # a peer group's: the peer policy
    cells: list[Cell] = field(default_factory=list)

    @property
    def id(self) -> str:
        return f"s{self.seed}-{self.kind}-{self.algo}"


def seed_values(config: SweepConfig) -> list[int]:
    return [config.seed + i for i in range(config.seeds)]


def build_groups(config: SweepConfig, sizes: list[tuple[int, str]]) -> list[Group]:
    """Every group of the grid, with its cells, in a fixed order (expensive kinds first, then by
    algorithm and seed)."""
    groups: list[Group] = []
    want_vinn = "vinn" in config.policies
    want_rep = "bc-rep" in config.policies
    for seed in seed_values(config):
        if want_vinn or want_rep:
            for algo in config.algos:
                if algo == RANDOM_ENCODER:  # the reference group below scores it (one path)
                    continue
                g = Group("encoder", seed, algo)
                for d, label in sizes:
                    if want_vinn:
                        g.cells.append(Cell(seed, algo, "vinn", d, label))
                    if want_rep:
                        g.cells.append(Cell(seed, algo, "bc-rep", d, label))
                groups.append(g)
        if "bc" in config.policies:
            groups.append(Group("bc", seed, SCRATCH,
                                [Cell(seed, SCRATCH, "bc", d, label) for d, label in sizes]))
        for peer in (p for p in config.policies if p in PEERS):
            groups.append(Group("peer", seed, peer,
                                [Cell(seed, SCRATCH, peer, d, label) for d, label in sizes]))
        ref = Group("reference", seed, RANDOM_ENCODER)
        for d, label in sizes:
            ref.cells.append(Cell(seed, RANDOM_ENCODER, "vinn", d, label))
            ref.cells.append(Cell(seed, NO_ENCODER, MEAN_POLICY, d, label))
        if config.sim_task and config.sim_episodes > 0:  # resolved: the sim can score here
            ref.cells += [Cell(seed, NO_ENCODER, p, 0, "-") for p in SIM_REFERENCES]
        groups.append(ref)
    groups.sort(key=lambda g: (GROUP_ORDER[g.kind], g.algo, g.seed))
    return groups


def shard_groups(groups: list[Group], shard: tuple[int, int] | None) -> list[Group]:
    """Shard ``i`` of ``n`` takes groups ``i, i+n, i+2n, ...`` of the fixed order."""
    if shard is None:
        return groups
    i, n = shard
    return groups[i::n]
