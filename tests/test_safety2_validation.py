"""train-encoder's per-epoch validation reports the report's measure, labelled (issue 11)."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from holodex_cli.vinn_core.metrics import ActionScale, mean_action_mse, vinn_offline
from holodex_cli.ablation.protocol import action_targets
from holodex_cli.io.dataset import Dataset
from holodex_cli.knn.embedding import embed_dataset
from holodex_cli.models.encoder_store import load_encoder
from holodex_cli.models.trainer import train_encoder
from holodex_cli.models.validation import MEASURE
from tests.models.conftest import tiny_config
from tests.synthetic import make_dataset


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("val")
    tiny_dataset, out = root / "ds", root / "enc"
    make_dataset(tiny_dataset, episodes=4, frames=16, size=32, seed=3)
    records = []

    class Keep(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    handler = Keep(level=logging.INFO)
    logger = logging.getLogger("holodex_cli.models.trainer")
    before = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        train_encoder(tiny_config(tiny_dataset, out, "byol", epochs=2, steps=None))
    finally:
        logger.removeHandler(handler)
        logger.setLevel(before)
    return tiny_dataset, out, records


def test_the_epoch_line_is_labelled_and_on_the_mean_predictor_scale(trained):
    _, out, lines = trained
    epoch = [l for l in lines if "held-out action MSE" in l]
    assert len(epoch) == 2
    assert all("z-scored, as in the report" in l and "mean-action predictor" in l
               and "untrained encoder" in l for l in epoch)
    last = json.loads((out / "curve.json").read_text())["validation"][-1]
    assert last["measure"] == MEASURE and last["mode"] == "relative"
    # z-scored by the training actions: the mean predictor scores about 1 where held-out
    # actions spread like training ones (a few here: the synthetic held-out episode differs)
    assert 0.5 < last["mean_action_mse"] < 5.0
    # VINN on the report's measure reads on the mean predictor's scale, not tens of times it
    assert last["mse_at_k"] < 3 * last["mean_action_mse"]
    deployed = last["deployed_rule"]  # the default val_mode "current" is kept beside, not headline
    assert deployed["mode"] == "current" and deployed["mse_at_k"] != last["mse_at_k"]


def test_the_headline_equals_the_reports_offline_metric(trained):
    path, out, _ = trained
    ds = Dataset.open(path)
    manifest = json.loads((out / "manifest.json").read_text())
    train_rows = ds.rows(manifest["config"]["episodes"])
    val_rows = ds.rows(manifest["config"]["val_episodes"])
    backbone, spec, _ = load_encoder(out)
    rows = np.arange(ds.num_frames)
    emb = np.zeros((ds.num_frames, spec.feature_dim), np.float32)
    emb[rows] = embed_dataset(backbone, spec, ds, ["cam_1"], rows)
    states, nxt = np.asarray(ds.states, np.float64), np.asarray(ds.next_indices())
    scale = ActionScale.from_actions(action_targets(states, nxt, train_rows))
    ev = vinn_offline(emb, train_rows, val_rows, states, nxt, [5], scale, mode="relative")
    last = manifest["validation"]["last"]
    assert last["mse_at_k"] == pytest.approx(ev.mse[5], rel=1e-3)
    target = action_targets(states, nxt, val_rows)
    assert last["mean_action_mse"] == pytest.approx(
        mean_action_mse(action_targets(states, nxt, train_rows), target, scale), rel=1e-6)
    assert manifest["validation"]["baseline"]["measure"] == MEASURE
