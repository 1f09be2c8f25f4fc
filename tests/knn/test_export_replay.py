"""export (bundle contents, options) and replay (actions for every frame, self-retrieval check)."""

import dataclasses
import json

import numpy as np
import pytest

from holodex_cli.artefact_kinds import POLICY
from holodex_cli.artifacts import hash_tree, seal_manifest, sha256_file
from holodex_cli.errors import OutputExistsError, UsageError
from holodex_cli.knn.export import export_policy
from holodex_cli.vinn_core.retrieval import VinnOptions
from holodex_cli.knn.replay import replay, write_actions
from holodex_cli.runtime import BundleIntegrityError, Policy
from tests.knn.helpers import make_bundle
from tests.synthetic import make_dataset


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    ds = make_dataset(root / "ds", episodes=3, frames=10, skip=3)
    path = make_bundle(root, ds, options={"k": 2, "weighting": "uniform", "buffer": 1})
    return root, ds, path


def test_bundle_layout_and_manifest(built):
    root, ds, path = built
    m = json.loads((path / "manifest.json").read_text())
    assert m["kind"] == "policy" and m["policy"]["type"] == "vinn"
    # the options given at export, every other one at its default (new options included)
    defaults = dataclasses.asdict(VinnOptions())
    assert m["policy"]["options"] == {**defaults, "k": 2, "weighting": "uniform", "k_ahead": 3, "buffer": 1}
    assert (defaults["temperature"], defaults["mode"], defaults["state_weight"]) == (1.0, "current", 0.0)
    assert set(m["files"]) == {"encoder/encoder.pt2", "encoder/backbone.pt", "encoder/encoder.onnx",
                               "index/index.faiss",
                               *(f"tables/{t}.npy" for t in ("state", "next_row", "episode", "frame",
                                                             "dataset_row", "timestamp"))}
    assert m["files"] == hash_tree(path)
    enc = m["encoder"]
    assert enc["arch"] == "small" and enc["image_size"] == 32 and enc["channel_order"] == "RGB"
    assert enc["mean"] == [0.5, 0.45, 0.4] and enc["memory_format"] == "channels_last"
    assert enc["onnx"] == "encoder/encoder.onnx" and enc["onnx_max_abs_error"] <= 1e-4
    assert enc["onnx_checked_on"] >= 1 and m["format_version"] == POLICY.format_version
    assert m["preprocess"]["camera_preprocess"]["cam_1"]["height"] == 32
    assert m["joint_names"] == ds.joint_names and m["rate_hz"] == 5.0
    assert m["source"]["dataset"]["manifest_sha256"] == sha256_file(ds.path / "manifest.json")
    assert m["vinn"]["num_rows"] == 30 and m["vinn"]["k_ahead"] == 3
    assert "torch" in m["provenance"]["versions"]


def test_export_options_and_k_ahead(built, tmp_path):
    root, ds, path = built
    s = export_policy(root / "policy_index", tmp_path / "p", {"k": 1, "k_ahead": 0, "mode": "relative"})
    assert s["options"]["k_ahead"] == 0
    nxt = np.load(tmp_path / "p" / "tables" / "next_row.npy")
    assert nxt.tolist() == list(range(30))  # k_ahead 0: the frame itself
    with pytest.raises(UsageError, match="unknown `weighting` 'best'"):
        export_policy(root / "policy_index", tmp_path / "q", {"weighting": "best"})
    with pytest.raises(OutputExistsError, match="`overwrite`"):
        export_policy(root / "policy_index", tmp_path / "p", {})


def test_replay_actions_and_self_retrieval(built):
    root, ds, path = built
    res = replay(path, ds.path)
    assert res.actions.shape == (30, 16) and res.frame.tolist() == list(range(10)) * 3
    chk = res.self_check
    assert chk["passed"] and chk["frames_checked"] == 30 and chk["misses"] == 0
    assert chk["self_hits"] + chk["duplicate_ties"] == 30 and chk["self_hits"] > 20
    assert chk["max_self_distance"] < 1e-5 and chk["action_mismatches"] == 0
    # the replay's actions are the runtime's, with reset() at every episode start
    p = Policy.load(path)
    for r in range(10, 20):
        np.testing.assert_array_equal(p.act({"cam_1": np.array(ds.images("cam_1")[r])}, ds.states[r]),
                                      res.actions[r])
    # overrides and an episode subset
    near = replay(path, ds.path, episodes=[1], overrides={"k": 1, "weighting": "nearest", "buffer": 0})
    nxt = ds.next_indices()
    hits = near.nearest_row == near.dataset_row
    want = ds.states[nxt[near.dataset_row]].astype(np.float64) - ds.states[near.dataset_row]
    np.testing.assert_array_equal(near.actions[hits], want[hits])
    with pytest.raises(UsageError, match="unknown `weighting`"):
        replay(path, ds.path, overrides={"weighting": "best"})


def test_replay_of_other_frames_skips_the_check(built, tmp_path):
    root, ds, path = built
    other = make_dataset(tmp_path / "other", episodes=1, frames=5, seed=7)
    res = replay(path, other.path)
    assert res.self_check is None and "no self-retrieval check" in res.notes[0]
    assert np.isfinite(res.actions).all()
    part = make_bundle(tmp_path, ds, name="part", episodes=[0, 2])
    res = replay(part, ds.path, episodes=[1])  # same dataset, episode not indexed
    assert res.self_check is None and "none of these frames" in res.notes[0]
    res = replay(part, ds.path, episodes=[1, 2])
    assert res.self_check["not_in_index"] == 10 and res.self_check["frames_checked"] == 10
    wrong = make_dataset(tmp_path / "wrong", episodes=1, frames=5, state_dim=4)
    with pytest.raises(UsageError, match="joints"):
        replay(path, wrong.path)


def test_a_broken_table_fails_the_self_retrieval_check(built, tmp_path):
    import shutil

    root, ds, path = built
    bad = tmp_path / "bad"
    shutil.copytree(path, bad)
    nxt = np.load(bad / "tables" / "next_row.npy")
    np.save(bad / "tables" / "next_row.npy", np.roll(nxt, 1))
    with pytest.raises(BundleIntegrityError, match="next_row.npy failed its sha256 check"):
        replay(bad, ds.path)
    m = json.loads((bad / "manifest.json").read_text())  # re-sign the tampered table
    m["files"]["tables/next_row.npy"] = sha256_file(bad / "tables" / "next_row.npy")
    (bad / "manifest.json").write_text(json.dumps(m))
    seal_manifest(bad)  # a forger re-seals too: what is left to catch it is the self-retrieval check
    res = replay(bad, ds.path)
    assert not res.self_check["passed"] and res.self_check["action_mismatches"] > 0


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_write_actions(built, tmp_path, suffix):
    root, ds, path = built
    res = replay(path, ds.path, episodes=[0])
    out = write_actions(res, tmp_path / f"actions{suffix}")
    if suffix == ".npz":
        z = np.load(out)
        np.testing.assert_array_equal(z["action"], res.actions)
        assert z["joint_names"].tolist() == ds.joint_names
    else:
        lines = out.read_text().splitlines()
        assert lines[0].startswith("episode,frame,dataset_row,nearest_row,nearest_distance,action.joint_0.0")
        assert len(lines) == 11
        np.testing.assert_array_equal(np.array(lines[3].split(",")[5:], float), res.actions[2])
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary left behind
    with pytest.raises(UsageError, match="must end in .npz or .csv"):
        write_actions(res, tmp_path / "a.json")
