"""``holodex act`` reports the held-out action error beside the self-retrieval check (issue 11)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from holodex_cli.vinn_core.metrics import ActionScale, mean_action_mse, vinn_offline, zscored_mse
from holodex_cli.cli import main
from holodex_cli.knn.replay import HELD_OUT_MEASURE, replay
from holodex_cli.runtime import Policy
from tests.knn.helpers import make_bundle
from tests.synthetic import make_dataset


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("heldout")
    ds = make_dataset(root / "ds", episodes=3, frames=10, skip=2)
    path = make_bundle(root, ds, options={"k": 3, "weighting": "softmax", "buffer": 2},
                       episodes=[0, 2])
    return root, ds, path


def test_held_out_error_is_the_reports_measure_on_unindexed_episodes(built):
    _, ds, path = built
    res = replay(path, ds.path)
    assert res.self_check["passed"] and res.self_check["frames_checked"] == 20
    h = res.held_out
    assert h["measure"] == HELD_OUT_MEASURE and h["episodes"] == [1] and h["frames"] == 10
    assert h["k_ahead"] == 2 and h["replayed_mode"] == "current"
    states, nxt = np.asarray(ds.states, np.float64), np.asarray(ds.next_indices(2))
    indexed, held = ds.rows([0, 2]), ds.rows([1])
    scale = ActionScale.from_actions(states[nxt[indexed]] - states[indexed])
    target = states[nxt[held]] - states[held]
    mine = res.episode == 1
    assert h["mse_as_replayed"] == pytest.approx(zscored_mse(res.actions[mine], target, scale))
    assert h["mean_action_mse"] == pytest.approx(
        mean_action_mse(states[nxt[indexed]] - states[indexed], target, scale))
    # the report's protocol, computed as the ablation does (stored embeddings as the database)
    policy = Policy.load(path)
    emb = np.zeros((ds.num_frames, policy.embedding_dim), np.float32)
    lookup = {int(r): i for i, r in enumerate(policy.tables["dataset_row"])}
    for r in indexed:
        emb[r] = policy.stored_embedding(lookup[int(r)])
    for r in held:
        emb[r] = policy.embed({"cam_1": np.array(ds.images("cam_1")[r])})
    ev = vinn_offline(emb, indexed, held, states, nxt, [3], scale, weighting="softmax", mode="relative")
    assert h["mse_report_protocol"] == pytest.approx(ev.mse[3], rel=1e-5)


def test_no_held_out_error_when_every_episode_is_indexed_or_the_data_differ(built, tmp_path):
    root, ds, path = built
    res = replay(path, ds.path, episodes=[0, 2])
    assert res.held_out is None and any("no held-out action error" in n for n in res.notes)
    other = make_dataset(tmp_path / "other", episodes=1, frames=5, seed=7)
    res = replay(path, other.path)
    assert res.held_out is None and "no held-out action error" in res.notes[0]
    only_held = replay(path, ds.path, episodes=[1])  # no indexed frame: no self check, still scored
    assert only_held.self_check is None and only_held.held_out["frames"] == 10


def test_act_prints_and_returns_the_held_out_error(built, capsys):
    _, ds, path = built
    with pytest.raises(SystemExit) as e:
        main(["act", str(path), str(ds.path)])
    out = capsys.readouterr().out  # the result goes to stdout, logs to stderr
    assert e.value.code == 0 and "self-retrieval passed" in out
    line = " ".join(out.split())
    assert "held-out action error on 10 frames of episode(s) 1 (MSE z-scored per joint" in line
    h = replay(path, ds.path).held_out
    assert (f"next step, the report's figure: {h['mse_report_protocol']:.3f} (a random demo frame "
            f"{h['random_pick_mse']:.3f}, the mean action {h['mean_action_mse']:.3f})") in line
    one = h["one_second"]
    assert one["frames_ahead"] == 5 and f"over 1 s (5 frames): {one['nearest']:.3f}" in line
    assert "as replayed (mode current, towards states)" in line
    with pytest.raises(SystemExit) as e:
        main(["act", str(path), str(ds.path), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert e.value.code == 0 and doc["held_out"]["episodes"] == [1]
    assert doc["held_out"]["mse_report_protocol"] == pytest.approx(replay(path, ds.path).held_out["mse_report_protocol"])
