"""VINN with the default rule turns the spin task's handle to its post in closed loop, where
random actions cannot: on the bundled 30 demos, a random-init encoder (no training, to keep this
quick) and the export defaults (nearest frame, recency buffer) must succeed on at least 8 of 30
episodes (it did on 14 when this was written). Random actions succeed on at most 5% of episodes
(the task's yardstick test), so 8/30 by chance has probability below 1e-3.
"""

import shutil
from pathlib import Path

import pytest

from holodex_cli.ablation import adapters

SAMPLES = Path(__file__).resolve().parents[2] / "data_samples" / "sim_spin"


@pytest.mark.slow
def test_default_vinn_beats_random_actions_in_closed_loop(tmp_path):
    reason = adapters.sim_unavailable_reason()
    if reason:
        pytest.skip(reason)
    if not SAMPLES.is_dir():
        pytest.skip(f"no {SAMPLES}")
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.io.ingest import IngestConfig, ingest
    from holodex_cli.vinn_core.retrieval import VinnOptions
    from holodex_cli.models.bc import RowView
    from holodex_cli.models.frames import STATS_SAMPLE, channel_stats
    from holodex_cli.runtime import Policy
    from holodex_cli.sim.evaluate import evaluate

    ingest([SAMPLES], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    cams, rows = list(ds.cameras), ds.rows()
    mean, std = channel_stats({c: RowView(ds.images(c), rows) for c in cams}, sample=STATS_SAMPLE, seed=0)
    backbone, spec = adapters.random_encoder("small-spatial", 64, cams, ds, 0, mean, std)
    emb = adapters.embed_rows(backbone, spec, ds, cams)
    d = VinnOptions()
    adapters.write_vinn_policy(tmp_path / "policy", backbone, spec, ds, cams, rows, emb[rows], k=d.k,
                               weighting=d.weighting, temperature=d.temperature, mode=d.mode,
                               buffer=d.buffer, source={"dataset": {"path": str(tmp_path / "ds")}})
    policy = Policy.load(tmp_path / "policy")
    vinn = evaluate(policy, "spin", episodes=30, seed=424242)
    rand = evaluate("random", "spin", episodes=30, seed=424242)
    assert vinn.successes >= 8, vinn.outcomes
    assert rand.successes <= 1
    # retrievals are measured, and the acted-on frames are far closer than a random demo's
    assert vinn.retrieval is not None and vinn.retrieval["policy"]["first_tick"]["angle_deg"] < 45
