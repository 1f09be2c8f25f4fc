"""act's self-retrieval check and held-out figure for every `target` (command, state, auto), on
datasets with and without a command topic; the quickstart's suggested `act` line exits 0."""

import json
import shutil

import numpy as np
import pytest

from holodex_cli.artifacts import seal_manifest, sha256_file
from holodex_cli.errors import UsageError
from holodex_cli.knn.export import export_policy
from holodex_cli.knn.replay import REPORT_MODE, replay
from holodex_cli.runtime import Policy
from holodex_cli.vinn_core.metrics import ActionScale, vinn_offline
from tests.commands.cli import run
from tests.knn.helpers import make_bundle
from bench._fixtures import COMMAND_LEAD
from tests.synthetic import make_dataset

NEAREST = {"k": 1, "weighting": "nearest", "buffer": 0, "min_step": 0.0}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("targets")
    with_cmd = make_dataset(root / "cmd", episodes=3, frames=10, skip=2, commands=True)
    plain = make_dataset(root / "plain", episodes=3, frames=10, skip=2)
    bundles = {}
    for name, ds in (("cmd", with_cmd), ("plain", plain)):
        for target in ("auto", "command", "state"):
            if name == "plain" and target == "command":
                continue
            bundles[name, target] = make_bundle(root, ds, options={**NEAREST, "target": target},
                                                name=f"{name}_{target}")
    return root, {"cmd": with_cmd, "plain": plain}, bundles


@pytest.mark.parametrize("name,target,acts_on", [("cmd", "auto", "command"), ("cmd", "command", "command"),
                                                 ("cmd", "state", "state"), ("plain", "auto", "state"),
                                                 ("plain", "state", "state")])
def test_self_retrieval_passes_for_every_target(datasets, name, target, acts_on):
    _, dss, bundles = datasets
    ds = dss[name]
    res = replay(bundles[name, target], ds.path)
    chk = res.self_check
    assert chk["passed"] and chk["target"] == acts_on and chk["action_mismatches"] == 0
    assert chk["frames_checked"] == 30 and chk["self_hits"] > 20
    # a self hit's action is the dataset's own target k ahead minus the state
    nxt = ds.next_indices()
    hits = res.nearest_row == res.dataset_row
    table = ds.commands if acts_on == "command" else ds.states
    want = table[nxt[res.dataset_row]].astype(np.float64) - ds.states[res.dataset_row]
    np.testing.assert_array_equal(res.actions[hits], want[hits])
    if acts_on == "command":  # the synthetic commands lead the states by COMMAND_LEAD
        moved = ds.states[nxt[res.dataset_row]].astype(np.float64) - ds.states[res.dataset_row]
        np.testing.assert_allclose(res.actions[hits] - moved[hits], COMMAND_LEAD, atol=1e-6)


def test_command_target_without_commands_is_refused_at_export(datasets, tmp_path):
    root, _, _ = datasets
    with pytest.raises(UsageError, match="`target` command needs the commanded joint targets"):
        export_policy(root / "plain_state_index", tmp_path / "p", {"target": "command"})


def test_a_tampered_command_table_still_fails_the_check(datasets, tmp_path):
    _, dss, bundles = datasets
    bad = tmp_path / "bad"
    shutil.copytree(bundles["cmd", "auto"], bad)
    cmd = np.load(bad / "tables" / "command.npy")
    np.save(bad / "tables" / "command.npy", cmd + np.float32(0.01))
    m = json.loads((bad / "manifest.json").read_text())
    m["files"]["tables/command.npy"] = sha256_file(bad / "tables" / "command.npy")
    (bad / "manifest.json").write_text(json.dumps(m))
    seal_manifest(bad)
    res = replay(bad, dss["cmd"].path)
    chk = res.self_check
    assert not chk["passed"] and chk["action_mismatches"] == chk["self_hits"] > 20


@pytest.mark.parametrize("target", ["auto", "state"])
def test_held_out_figure_is_the_ablations_on_the_same_frames(datasets, tmp_path, target):
    """act's "report's protocol" figure is metrics.vinn_offline's on the same neighbours, the same
    targets (measured states) and scale, whatever the bundle acts on."""
    root, dss, _ = datasets
    ds = dss["cmd"]
    path = make_bundle(tmp_path, ds, name=f"part_{target}", options={"target": target},
                       episodes=[0, 2])
    res = replay(path, ds.path)
    held = res.held_out
    assert held["episodes"] == [1] and held["frames"] == 10 and held["report_protocol"]["mode"] == REPORT_MODE
    p = Policy.load(path)
    emb = np.stack([p.embed({"cam_1": np.asarray(ds.images("cam_1")[r])}) for r in range(ds.num_frames)])
    nxt = np.asarray(ds.next_indices())
    db, q = ds.rows([0, 2]), ds.rows([1])
    scale = ActionScale.from_actions(ds.states[nxt[db]].astype(np.float64) - ds.states[db])
    ev = vinn_offline(emb, db, q, ds.states, nxt, [1], scale, weighting="nearest", mode=REPORT_MODE)
    assert held["mse_report_protocol"] == pytest.approx(ev.mse[1], rel=1e-9)
    assert held["mse_report_protocol"] > 0 and np.isfinite(held["mean_action_mse"])


def test_the_quickstarts_suggested_act_line_exits_0(tmp_path, capsys):
    """`holodex act OUT/policy OUT/dataset` on a quickstart-like bundle: a dataset with a command
    topic, the default options (target auto -> command), the index on the training split."""
    ds = make_dataset(tmp_path / "dataset", episodes=4, frames=12, commands=True)
    policy = make_bundle(tmp_path, ds, options={"k": 1}, episodes=[0, 1, 3])
    assert json.loads((policy / "manifest.json").read_text())["policy"]["options"]["target"] == "auto"
    code, out, err = run(capsys, "act", policy, ds.path, quiet=False)
    assert code == 0, err
    assert "self-retrieval passed" in out and "0 action mismatches over 36 frames" in out
    assert "held-out action error on 12 frames of episode(s) 2" in out
