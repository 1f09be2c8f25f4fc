import pytest

from holodex_cli.ablation.config import SweepConfig, parse_demos, parse_shard
from holodex_cli.ablation.grid import build_groups, shard_groups
from holodex_cli.ablation.protocol import derived_seed, make_split, resolve_demos
from holodex_cli.errors import UsageError


def test_split_is_fixed_per_seed_disjoint_and_complete():
    a, b = make_split(range(10), seed=3, val_episodes=2), make_split(range(10), seed=3, val_episodes=2)
    assert a == b
    assert len(a.val) == 2 and not set(a.val) & set(a.train)
    assert sorted(a.val + a.train) == list(range(10))
    assert make_split(range(10), seed=4, val_episodes=2).train != a.train


def test_subsets_are_nested_and_sized():
    s = make_split(range(12), seed=0, val_episodes=2)
    sizes = [1, 2, 5, 10]
    subsets = [set(s.subset(d)) for d in sizes]
    assert [len(x) for x in subsets] == sizes
    assert all(x <= y for x, y in zip(subsets, subsets[1:]))
    with pytest.raises(UsageError, match="11 demos asked"):
        s.subset(11)


def test_derived_seed_is_stable():
    assert derived_seed(0, "split") == derived_seed(0, "split")
    assert derived_seed(0, "split") != derived_seed(1, "split") != derived_seed(0, "sim")
    # crc32-based, so the same on every run and machine (Python's hash() is salted per process)
    import zlib

    want = zlib.crc32(b"/s0-bc-scratch-d1", zlib.crc32(b"7")) & 0x7FFFFFFF
    assert derived_seed(7, "s0-bc-scratch-d1") == want


def test_resolve_demos_labels_all_and_dedupes():
    assert resolve_demos([1, 5, "all", 5], 5) == [(1, "1"), (5, "all")]
    assert resolve_demos(parse_demos("all,2"), 7) == [(2, "2"), (7, "all")]


def test_groups_and_shards_partition_the_grid():
    cfg = SweepConfig(algos=["byol", "vicreg"], seeds=3)
    sizes = [(1, "1"), (2, "2"), (4, "all")]
    groups = build_groups(cfg, sizes)
    # per seed: 2 encoder groups, 1 BC group, 1 reference group
    assert len(groups) == 3 * 4
    assert [g.kind for g in groups[:6]] == ["encoder"] * 6  # expensive groups first
    cells = [c.id for g in groups for c in g.cells]
    assert len(cells) == len(set(cells)) == 3 * 3 * (2 * 2 + 1 + 2)
    parts = [shard_groups(groups, (i, 5)) for i in range(5)]
    ids = [g.id for p in parts for g in p]
    assert sorted(ids) == sorted(g.id for g in groups) and len(ids) == len(set(ids))
    # encoder groups are spread over the shards
    assert all(sum(g.kind == "encoder" for g in p) >= 1 for p in parts)


def test_shards_take_the_same_mix_of_algorithms():
    """Two algorithms (whose encoders cost differently) x 2 seeds over 2 shards: one of each per
    shard, not both of one algorithm in a shard (bench/ablate_executors.py, docs/cluster.md)."""
    groups = build_groups(SweepConfig(algos=["byol", "simclr"], seeds=2), [(1, "1")])
    for i in range(2):
        encoders = [g for g in shard_groups(groups, (i, 2)) if g.kind == "encoder"]
        assert sorted(g.algo for g in encoders) == ["byol", "simclr"]


def test_fingerprint_ignores_grid_axes_and_execution_details():
    a = SweepConfig(algos=["byol"], demos=[1], seeds=1)
    b = SweepConfig(algos=["byol", "simclr"], demos=[1, 5], seeds=3, device="cuda", keep_policies=True)
    assert a.fingerprint() == b.fingerprint()
    assert a.fingerprint() != SweepConfig(encoder_steps=10).fingerprint()


@pytest.mark.parametrize("text, message", [("3", "i/n"), ("2/2", "0 <= i < n"), ("a/b", "i/n")])
def test_bad_shard(text, message):
    with pytest.raises(UsageError, match=message):
        parse_shard(text)
    assert parse_shard("1/4") == (1, 4)
