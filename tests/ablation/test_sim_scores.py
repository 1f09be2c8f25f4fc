"""Closed-loop scores in a sweep of a sim-recorded dataset (skipped without the sim extra)."""

import shutil
from pathlib import Path

import pytest

from holodex_cli.ablation import adapters, load_sweep, run_sweep
from holodex_cli.errors import UsageError
from tests.ablation.conftest import tiny_config

SAMPLES = Path(__file__).resolve().parents[2] / "data_samples" / "sim_spin"


@pytest.fixture(scope="module")
def sim_dataset(tmp_path_factory):
    reason = adapters.sim_unavailable_reason()
    if reason:
        pytest.skip(reason)
    if not SAMPLES.is_dir():
        pytest.skip(f"no {SAMPLES}")
    from holodex_cli.io.ingest import IngestConfig, ingest

    tmp = tmp_path_factory.mktemp("sim")
    (tmp / "rec").mkdir()
    for p in sorted(SAMPLES.glob("*.mcap"))[:4]:
        shutil.copy(p, tmp / "rec" / p.name)
    ingest([tmp / "rec"], tmp / "ds", IngestConfig(size=32))
    return tmp / "ds"


def test_sweep_of_a_sim_dataset_scores_policies_in_closed_loop(sim_dataset, tmp_path):
    cfg = tiny_config(policies=["vinn", "bc"], demos=["all"], seeds=1, sim_episodes=1,
                      encoder_steps=2)
    s = run_sweep(sim_dataset, tmp_path / "sw", cfg)
    assert s["sim"]["task"] == "spin"
    # VINN (trained and random-init encoder) and BC, each on training and unseen objects; the
    # mean predictor is not scored; the scripted teacher, random actions, blind replay and
    # state-only nearest neighbour are, on the same episodes
    assert s["counters"]["sim_evaluations"] == 6
    assert s["counters"]["sim_reference_evaluations"] == 8
    cells = {c["id"]: c for c in load_sweep([tmp_path / "sw"]).cells}
    for cid in ("s0-vinn-byol-d3", "s0-bc-scratch-d3", "s0-vinn-random-d3"):
        sim = cells[cid]["sim"]
        assert sim["task"] == "spin"
        for objects in ("train", "unseen"):
            assert sim[objects]["episodes"] == 1 and sim[objects]["successes"] in (0, 1)
            lo, hi = sim[objects]["ci95"]
            assert 0.0 <= lo <= sim[objects]["rate"] <= hi <= 1.0
    assert cells["s0-mean-none-d3"]["sim"] is None
    # VINN's retrievals are measured against the privileged object pose (the sim records it)
    retrieval = cells["s0-vinn-byol-d3"]["sim"]["train"]["retrieval"]
    assert retrieval["episodes"] == 1 and "angle_deg" in retrieval["policy"]["first_tick"]
    best, got = retrieval["best_demo"]["first_tick"], retrieval["policy"]["first_tick"]
    assert sum(best.values()) <= sum(got.values()) + 1e-6  # the cost: mm + degrees
    teacher = cells["s0-teacher-none-d0"]["sim"]["train"]
    assert teacher["episodes"] == 1 and cells["s0-teacher-none-d0"]["mse"] is None
    assert {"s0-random-policy-none-d0", "s0-replay-none-d0", "s0-state-nn-none-d0"} <= set(cells)

    from holodex_cli.reporting.report import build_report

    rep = build_report([tmp_path / "sw"], tmp_path / "report")
    assert "success" in rep["tables_csv"]
    success = next(t for t in rep["tables"] if t["title"].startswith("Closed-loop"))
    assert [r[0] for r in success["rows"]][-4:] == [
        "Scripted teacher (privileged, ref.)", "Random actions (ref.)",
        "Blind replay of a demo (ref.)", "Joint-state nearest neighbour (ref.)"]
    assert any(t["title"].startswith("Retrieval quality") for t in rep["tables"])
    # one dataset size: a curve over sizes would be a point per line, so no plot
    assert not any(f.endswith("success_vs_demos.png") for f in rep["figures"])


def test_unknown_sim_task_is_a_clear_error(sim_dataset, tmp_path):
    with pytest.raises(UsageError, match="unknown task 'juggle'"):
        run_sweep(sim_dataset, tmp_path / "sw", tiny_config(sim_task="juggle", sim_episodes=1))


def test_sim_task_on_a_foreign_rig_fails_before_training(sim_dataset, tmp_path):
    from tests.synthetic import make_dataset

    make_dataset(tmp_path / "real", episodes=3, frames=6, state_dim=4)
    with pytest.raises(UsageError, match="dataset's 4 joints are not the sim hand's 16"):
        run_sweep(tmp_path / "real", tmp_path / "sw", tiny_config(sim_task="spin", sim_episodes=1,
                                                                  demos=[1]))
    assert not (tmp_path / "sw").exists()
