"""The evaluation protocol: per seed a fixed split by episode, nested random demo subsets.

Per seed value ``s`` the episodes are shuffled once with a generator seeded by ``s``; the first
``val_episodes`` are held out (they never reach an encoder or a head), the rest, in shuffled
order, are the training episodes. A dataset size of ``d`` demos is the first ``d`` training
episodes of that order: a seeded random subset, nested across sizes (the 5-demo database
contains the 2-demo one), which makes the curves over dataset size less noisy.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from holodex_cli.errors import UsageError


def derived_seed(seed: int, *tags: str | int) -> int:
    """A stable 32-bit seed from a base seed and names (Python's hash() is salted per run)."""
    h = zlib.crc32(str(int(seed)).encode())
    for t in tags:
        h = zlib.crc32(f"/{t}".encode(), h)
    return int(h & 0x7FFFFFFF)


@dataclass
class Split:
    seed: int
    train: list[int]  # training episode numbers, in the seeded order subsets are taken from
    val: list[int]  # held-out episode numbers (sorted)

    def subset(self, demos: int) -> list[int]:
        """The first ``demos`` training episodes of this seed's order, sorted."""
        if demos > len(self.train):
            raise UsageError(f"{demos} demos asked, but seed {self.seed}'s split has only "
                             f"{len(self.train)} training episodes")
        return sorted(self.train[:demos])


def default_val_episodes(num_episodes: int) -> int:
    return max(1, int(round(0.2 * num_episodes)))


def make_split(episodes: Sequence[int], seed: int, val_episodes: int) -> Split:
    eps = list(episodes)
    order = np.random.default_rng(derived_seed(seed, "split")).permutation(len(eps))
    shuffled = [int(eps[i]) for i in order]
    return Split(seed=seed, train=shuffled[val_episodes:], val=sorted(shuffled[:val_episodes]))


def check_split_sizes(num_episodes: int, val_episodes: int, demos: Sequence[int | str],
                      dataset_path: Any = None) -> int:
    """Number of training episodes; clear errors for an empty split or too many demos."""
    if num_episodes < 2:
        raise UsageError(f"the dataset has {num_episodes} episode(s); a split by episode needs at "
                         f"least 2 (one to train on, one held out)", path=dataset_path)
    if val_episodes < 1:
        raise UsageError("`val_episodes` must be >= 1: the held-out split would be empty",
                         path=dataset_path)
    n_train = num_episodes - val_episodes
    if n_train < 1:
        raise UsageError(f"`val_episodes` {val_episodes} leaves no training episodes (the dataset "
                         f"has {num_episodes}); use at most {num_episodes - 1}", path=dataset_path)
    asked = [d for d in demos if d != "all"]
    too_many = [d for d in asked if int(d) > n_train]
    if too_many:
        raise UsageError(f"`demos` {max(too_many)} asks for more demos than exist: the dataset has "
                         f"{num_episodes} episodes, {val_episodes} held out, so at most {n_train} "
                         f"training demos (use 'all' for every training episode)",
                         path=dataset_path)
    return n_train


def resolve_demos(demos: Sequence[int | str], n_train: int) -> list[tuple[int, str]]:
    """``[1, 5, "all"]`` -> sorted unique ``[(1, "1"), (5, "5"), (n_train, "all")]``."""
    out: dict[int, str] = {}
    for d in demos:
        if d == "all":
            out[n_train] = "all"
        else:
            out.setdefault(int(d), str(int(d)))
    return sorted(out.items())


def action_targets(states: np.ndarray, next_index: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``s_{t+k} - s_t`` for ``rows`` (``next_index`` already clamped inside each episode)."""
    states = np.asarray(states, dtype=np.float64)
    return states[next_index[rows]] - states[rows]
