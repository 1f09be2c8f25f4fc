"""ACT and Diffusion Policy as sweep policies: trained per dataset size on the same demos and
scored on the same episodes as VINN, in the report's success table and curve (skipped without
lerobot or the sim); without lerobot, asking for them is one clear line before any work."""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

import pytest

from holodex_cli.errors import UsageError
from tests.ablation.conftest import tiny_config

SAMPLES = Path(__file__).resolve().parents[2] / "data_samples" / "sim_spin"
HAS_LEROBOT = importlib.util.find_spec("lerobot") is not None
PLAIN_FINGERPRINT_0_4_0 = "1311d5b45ab588ea"  # SweepConfig().fingerprint() of holodex 0.4.0


@pytest.mark.skipif(HAS_LEROBOT, reason="lerobot is installed here")
def test_peers_without_lerobot_are_refused_before_any_work(tmp_path):
    with pytest.raises(UsageError, match=r'`policies` act come from the optional lerobot package: '
                                         r'pip install "holodex-vinn\[lerobot\]"'):
        tiny_config(policies=["vinn", "act"]).validate()


def test_an_unknown_policy_names_the_peers_among_the_choices():
    with pytest.raises(UsageError, match="choose from vinn, bc, bc-rep, act, diffusion"):
        tiny_config(policies=["vinn", "pi0"]).validate()


@pytest.mark.skipif(not HAS_LEROBOT, reason="needs the lerobot extra")
@pytest.mark.timeout(900)
def test_a_sweep_scores_the_peers_beside_vinn(tmp_path):
    os.environ["HF_HUB_OFFLINE"] = "1"
    from holodex_cli.ablation import adapters, load_sweep, run_sweep

    if adapters.sim_unavailable_reason() or not SAMPLES.is_dir():
        pytest.skip(adapters.sim_unavailable_reason() or f"no {SAMPLES}")
    from holodex_cli.io.ingest import IngestConfig, ingest
    from holodex_cli.reporting.report import build_report

    (tmp_path / "rec").mkdir()
    for p in sorted(SAMPLES.glob("*.mcap"))[:4]:
        shutil.copy(p, tmp_path / "rec" / p.name)
    ingest([tmp_path / "rec"], tmp_path / "ds", IngestConfig(size=32))
    cfg = tiny_config(policies=["vinn", "act", "diffusion"], demos=[1, "all"], seeds=1, sim_episodes=1,
                      sim_unseen=False, encoder_steps=2, peer_steps=2, peer_batch_size=2)
    summary = run_sweep(tmp_path / "ds", tmp_path / "sw", cfg)
    assert summary["counters"]["peer_trainings"] == 4  # 2 peers x 2 sizes
    cells = {c["id"]: c for c in load_sweep([tmp_path / "sw"]).cells}
    for peer in ("act", "diffusion"):
        for d in (1, 3):
            cell = cells[f"s0-{peer}-scratch-d{d}"]
            assert cell["mse"] is None and cell["steps"] == 2 and len(cell["train_episodes"]) == d
            assert cell["sim"]["train"]["episodes"] == 1 and cell["sim"]["task"] == "spin"
    # the same closed-loop episodes as VINN's
    vinn = cells["s0-vinn-byol-d3"]["sim"]["train"]["outcomes"]
    act = cells["s0-act-scratch-d3"]["sim"]["train"]["outcomes"]
    assert [o["object"] for o in vinn] == [o["object"] for o in act]
    rep = build_report([tmp_path / "sw"], tmp_path / "report")
    success = next(t for t in rep["tables"] if t["title"].startswith("Closed-loop"))
    names = [r[0] for r in success["rows"]]
    assert "ACT (LeRobot)" in names and "Diffusion Policy (LeRobot)" in names
    assert any(f.endswith("success_vs_demos.png") for f in rep["figures"])


def test_the_peer_settings_leave_an_older_sweeps_fingerprint_as_it_was():
    from holodex_cli.ablation.config import SweepConfig

    plain = SweepConfig()
    assert "peer_steps" not in plain.protocol() and "peer_batch_size" not in plain.protocol()
    # the fingerprint of SweepConfig() as 0.4.0 wrote it
    assert plain.fingerprint() == PLAIN_FINGERPRINT_0_4_0
    other = SweepConfig(peer_steps=500)
    assert other.protocol()["peer_steps"] == 500 and other.fingerprint() != plain.fingerprint()
