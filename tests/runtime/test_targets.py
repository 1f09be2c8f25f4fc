"""Bundles that carry the commanded joint targets: what the runtime moves towards."""

import json

import numpy as np
import pytest

from holodex_cli.artefact_kinds import POLICY
from holodex_cli.errors import UsageError
from holodex_cli.knn.index_store import load_index
from holodex_cli.runtime import BundleError, Policy
from tests.knn.helpers import make_bundle
from tests.synthetic import make_dataset

from bench._fixtures import COMMAND_LEAD


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    root = tmp_path_factory.mktemp("targets")
    with_cmd = make_dataset(root / "cmd", episodes=3, frames=10, commands=True)
    without = make_dataset(root / "plain", episodes=3, frames=10)
    return (with_cmd, make_bundle(root, with_cmd, name="cmd_policy"),
            without, make_bundle(root, without, name="plain_policy"), root)


def _act(policy, ds, row):
    return policy.act({"cam_1": np.array(ds.images("cam_1")[row])}, ds.states[row])


def test_the_default_moves_to_the_commanded_target_where_the_bundle_has_one(bundles):
    ds, path, _, _, root = bundles
    assert "command" in load_index(root / "cmd_policy_index").tables
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest["format_version"] == POLICY.format_version and "tables/command.npy" in manifest["files"]
    assert manifest["vinn"]["tables"]["command"] == "tables/command.npy"
    p = Policy.load(path, min_step=0.0)
    assert p.target_source == "command"
    row = 3
    a = _act(p, ds, row)
    chosen = p.explain()[0]
    nxt = chosen["next_row"]
    states = np.asarray(ds.states, dtype=np.float64)
    np.testing.assert_allclose(a, states[nxt] + COMMAND_LEAD - states[row], atol=1e-6)
    s = Policy.load(path, min_step=0.0, target="state")
    assert s.target_source == "state"
    np.testing.assert_allclose(_act(s, ds, row), states[nxt] - states[row], atol=1e-6)


def test_a_bundle_without_commands_moves_to_states_and_refuses_target_command(bundles):
    _, _, ds, path, root = bundles
    p = Policy.load(path)
    assert p.target_source == "state" and p.options()["target"] == "auto"
    with pytest.raises(BundleError, match="`target` command needs the commanded joint targets"):
        Policy.load(path, target="command")
    from holodex_cli.knn.export import export_policy

    with pytest.raises(UsageError, match="these demos have none"):
        export_policy(root / "plain_policy_index", root / "refused", {"target": "command"})
    assert not (root / "refused").exists()
