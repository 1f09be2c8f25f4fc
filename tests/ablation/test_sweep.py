import csv
import json
import math
import shutil

import pytest

from holodex_cli.ablation import load_sweep, merge_sweeps, run_sweep
from holodex_cli.errors import UsageError
from tests.ablation.conftest import tiny_config

CELLS_PER_SEED = 2 * 5  # 2 sizes x (VINN, BC-Rep, BC, random-init VINN, mean action)


def _cells(path):
    return {c["id"]: c for c in load_sweep([path]).cells}


def test_tiny_sweep_end_to_end(full_sweep):
    out, s = full_sweep
    assert s["cells_in_grid"] == s["cells_computed"] == s["cells_on_disk"] == 2 * CELLS_PER_SEED
    c = s["counters"]
    # one encoder per (algo, seed), one embedding pass per encoder, reused for every size and k
    assert c["encoder_trainings"] == 2 and c["embedding_passes"] == 2
    assert c["reference_embedding_passes"] == 2
    assert c["bc_trainings"] == 4 and c["bc_rep_head_trainings"] == 4
    cells = _cells(out)
    assert {k for k in cells if k.startswith("s0-")} == {
        f"s0-{p}-{a}-d{d}" for d in (1, 4)
        for p, a in [("vinn", "byol"), ("bc-rep", "byol"), ("bc", "scratch"), ("vinn", "random"),
                     ("mean", "none")]}
    for cell in cells.values():
        assert math.isfinite(cell["mse"]) and cell["mse"] >= 0
        assert not set(cell["train_episodes"]) & set(cell["val_episodes"])
        assert len(cell["train_episodes"]) == cell["demos"]
    assert set(cells["s0-vinn-byol-d4"]["mse_by_k"]) == {"1", "3"}
    assert cells["s0-vinn-byol-d4"]["demos_label"] == "all"
    # nested subsets: the 1-demo database is inside the 4-demo one
    assert set(cells["s1-vinn-byol-d1"]["train_episodes"]) <= set(cells["s1-vinn-byol-d4"]["train_episodes"])
    # held-out episodes never reached the encoder
    for seed in (0, 1):
        enc = json.loads((out / "encoders" / f"byol-s{seed}" / "manifest.json").read_text())
        val = cells[f"s{seed}-vinn-byol-d1"]["val_episodes"]
        assert not set(enc["config"]["episodes"]) & set(val)
    assert (out / "curves" / "byol-s0.json").is_file()
    assert (out / "neighbours" / "s0-vinn-byol-d4.npz").is_file()
    results = json.loads((out / "results.json").read_text())
    assert sorted(c["id"] for c in results["cells"]) == sorted(cells)


def test_rerun_resumes_and_trains_nothing(full_sweep, sweep_dataset, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(full_sweep[0], out)
    again = run_sweep(sweep_dataset, out, tiny_config())
    assert again["cells_computed"] == 0 and again["cells_skipped"] == 2 * CELLS_PER_SEED
    assert all(v == 0 for v in again["counters"].values())
    # a lost cell is recomputed from the cached encoder and embeddings
    lost = out / "cells" / "s1-vinn-byol-d1.json"
    before = json.loads(lost.read_text())
    lost.unlink()
    third = run_sweep(sweep_dataset, out, tiny_config())
    assert third["cells_computed"] == 1
    assert third["counters"]["encoder_trainings"] == 0 and third["counters"]["embedding_passes"] == 0
    assert json.loads(lost.read_text())["mse_by_k"] == pytest.approx(before["mse_by_k"])


def test_union_of_shards_equals_full_run(full_sweep, sweep_dataset, tmp_path):
    n = 3
    shards = [tmp_path / f"shard{i}" for i in range(n)]
    summaries = [run_sweep(sweep_dataset, p, tiny_config(), shard=(i, n)) for i, p in enumerate(shards)]
    assert sum(s["cells_computed"] for s in summaries) == 2 * CELLS_PER_SEED
    assert sum(s["counters"]["encoder_trainings"] for s in summaries) == 2  # each encoder once
    ids = [set(_cells(p)) for p in shards]
    assert all(not (a & b) for i, a in enumerate(ids) for b in ids[i + 1:])  # disjoint slices
    merged = merge_sweeps(shards, tmp_path / "merged")
    assert merged["cells"] == 2 * CELLS_PER_SEED
    full, union = _cells(full_sweep[0]), _cells(tmp_path / "merged")
    assert set(full) == set(union)
    for cid, cell in full.items():
        assert union[cid]["mse"] == pytest.approx(cell["mse"], rel=1e-6, abs=1e-9), cid
        assert union[cid]["train_episodes"] == cell["train_episodes"]


def test_report_tables_match_the_results_file(full_sweep, tmp_path):
    from holodex_cli.reporting.report import build_report
    from holodex_cli.reporting.tables import mean_std

    out, _ = full_sweep
    rep = build_report([out], tmp_path / "report")
    results = json.loads((out / "results.json").read_text())
    rows = list(csv.DictReader(open(rep["tables_csv"]["mse"])))
    assert len(rows) == 10  # 5 methods x 2 sizes
    for row in rows:
        vals = [c["mse"] for c in results["cells"] if c["policy"] == row["policy"]
                and c["algo"] == row["algo"] and c["demos"] == int(row["demos"])]
        m, s = mean_std(vals)
        assert float(row["mse_mean"]) == pytest.approx(m)
        assert float(row["mse_std"]) == pytest.approx(s)
        assert int(row["seeds"]) == 2
    html = (tmp_path / "report" / "report.html").read_text()
    assert "data:image/png;base64," in html and 'src="figures/' not in html
    for name in ("error_vs_demos", "encoder_loss", "neighbours_byol"):
        assert (tmp_path / "report" / "figures" / f"{name}.png").is_file()
    # the default `nearest` weighting: every k scores the same, so no error-vs-k plot
    assert not (tmp_path / "report" / "figures" / "error_vs_k.png").exists()
    assert "VINN (BYOL)" in (tmp_path / "report" / "report.md").read_text()


def test_changed_protocol_is_refused_on_resume(full_sweep, sweep_dataset, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(full_sweep[0], out)
    with pytest.raises(UsageError, match="different protocol settings.*bc_steps"):
        run_sweep(sweep_dataset, out, tiny_config(bc_steps=5))


def test_a_sweep_scored_on_another_rig_is_refused_on_resume(full_sweep, sweep_dataset, tmp_path):
    # the sim's control and VINN's target are protocol: a sweep scored with ramped targets is
    # not resumed with stepped ones
    import json

    out = tmp_path / "old"
    shutil.copytree(full_sweep[0], out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["protocol"]["sim_control"] == "ramp" and manifest["protocol"]["target"] == "auto"
    with pytest.raises(UsageError, match="different protocol settings.*sim_control: 'ramp' -> 'step'"):
        run_sweep(sweep_dataset, out, tiny_config(sim_control="step"))


@pytest.mark.parametrize("changes, message", [
    (dict(sim_control="jump"), "`sim_control` must be one of ramp, step, got 'jump'"),
    (dict(target="plan"), "unknown `target` 'plan'"),
    (dict(target="command"), "`target` command needs the commanded joint targets, and these demos "
                             "have none"),  # before the first cell, not at its bundle
    (dict(algos=["byol", "dino"]), "unknown algorithm.*dino.*byol, simclr, vicreg, mocov3"),
    (dict(policies=["vinn", "gail"]), "unknown policy.*gail"),
    (dict(demos=[1, 10]), "`demos` 10 asks for more demos than exist.*at most 4"),
    (dict(val_episodes=5), "leaves no training episodes"),
    (dict(val_episodes=0), "held-out"),
    (dict(k=[0, 3]), "`k` values must be >= 1"),
    (dict(policy_k=4), "`policy_k` 4 must be one of `k`"),
])
def test_bad_input_is_a_clear_error(sweep_dataset, tmp_path, changes, message):
    with pytest.raises(UsageError, match=message):
        run_sweep(sweep_dataset, tmp_path / "sw", tiny_config(**changes))
    assert not (tmp_path / "sw").exists()


def test_single_episode_dataset_has_no_split(tmp_path):
    from tests.synthetic import make_dataset

    make_dataset(tmp_path / "one", episodes=1, frames=6, state_dim=4)
    with pytest.raises(UsageError, match="needs at\\s+least 2"):
        run_sweep(tmp_path / "one", tmp_path / "sw", tiny_config())


def test_the_sweeps_vinn_rule_is_checked_by_the_rules_own_validation():
    from holodex_cli.ablation.config import SweepConfig

    for changes, message in (({"buffer": -1}, "`buffer` must be an integer >= 0, got -1"),
                             ({"weighting": "max"}, "unknown `weighting` 'max'"),
                             ({"min_step": -0.5}, "`min_step` must be >= 0"),
                             ({"offline_mode": "sideways"},
                              "`offline_mode` must be one of current, relative, got 'sideways'")):
        with pytest.raises(UsageError, match=message):
            SweepConfig(**changes).validate()
