"""The lazy registries: SSL methods, sim tasks, readers and policy types are name -> "module:attr"
maps whose entries resolve to the right kind of thing, and importing a registry imports none of
its entries (so adding one is one module plus one registry line)."""

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from holodex_cli.errors import UsageError

ROOT = Path(__file__).resolve().parents[1]


def _load(target: str):
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


def test_every_ssl_method_resolves_to_its_class_and_feeds_the_other_stages():
    from holodex_cli.ablation.config import SSL_ALGOS, head_options
    from holodex_cli.models.ssl import METHODS, SSLMethod, method_class, method_label, method_names
    from holodex_cli.reporting.tables import ALGO_NAMES, ALGO_ORDER

    assert method_names() == ["byol", "simclr", "vicreg", "mocov3"]
    for name, entry in METHODS.items():
        cls = method_class(name)
        assert cls is _load(entry.target) and issubclass(cls, SSLMethod) and cls.name == name
        assert ALGO_NAMES[name] == method_label(name) == entry.label
    assert SSL_ALGOS == tuple(method_names())
    assert [ALGO_ORDER[a] for a in ("byol", "simclr", "vicreg", "mocov3", "scratch", "random", "none")] \
        == list(range(7))
    assert head_options(["byol", "simclr", "vicreg", "mocov3"], 64) == {
        "byol": {"proj_hidden_dim": 64, "pred_hidden_dim": 64}, "simclr": {"proj_hidden_dim": 64},
        "vicreg": {"proj_hidden_dim": 64, "proj_dim": 64},
        "mocov3": {"proj_hidden_dim": 64, "pred_hidden_dim": 64}}
    with pytest.raises(UsageError, match="unknown algorithm 'swav'; choose one of byol, simclr"):
        method_class("swav")


def test_every_sim_task_and_reader_and_policy_type_resolves():
    from holodex_cli.io.sources import DETECTORS, READERS
    from holodex_cli.runtime.base import POLICY_TYPES, Policy
    from holodex_cli.sim.tasks import _FACTORIES, Task, task_names

    assert task_names() == sorted(_FACTORIES)
    for target in _FACTORIES.values():
        assert issubclass(_load(target), Task)
    assert set(READERS) == {"mcap", "rosbag2-mcap", "ros1-bag", "rosbag2-sqlite3", "lerobot"}
    for target in (*READERS.values(), *DETECTORS):
        assert callable(_load(target))
    for name, target in POLICY_TYPES.items():
        cls = _load(target)
        assert issubclass(cls, Policy) and cls.policy_type == name


def test_importing_a_registry_imports_none_of_its_entries():
    code = """
import json, sys
import holodex_cli.cli, holodex_cli.models.ssl, holodex_cli.sim.tasks, holodex_cli.io.sources
from holodex_cli.models.ssl import METHODS
from holodex_cli.sim.tasks import _FACTORIES
from holodex_cli.io.sources import DETECTORS, READERS
entries = ([e.target for e in METHODS.values()] + list(_FACTORIES.values()) + list(READERS.values())
           + [t for t in DETECTORS if not t.startswith("holodex_cli.io.sources:")])
print(json.dumps(sorted({t.split(":")[0] for t in entries} & set(sys.modules))
                 + [m for m in ("torch", "mujoco", "faiss") if m in sys.modules]))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert json.loads(out.stdout) == []
