import json

import numpy as np
import pytest
import torch

from holodex_cli.artefact_kinds import ENCODER
from holodex_cli.artifacts import read_manifest, sha256_file
from holodex_cli.io.dataset import Dataset
from holodex_cli.models import trainer as trainer_module
from holodex_cli.models.embed import embed
from holodex_cli.models.encoder_store import load_encoder
from holodex_cli.models.trainer import train_encoder
from tests.models.conftest import tiny_config
from tests.synthetic import make_dataset


def losses(out):
    return [r["loss"] for r in json.loads((out / "curve.json").read_text())["train"]]


@pytest.mark.parametrize("algo", ["byol", "simclr", "vicreg", "mocov3"])
def test_every_method_trains_and_its_loss_falls(tiny_dataset, tmp_path, algo):
    out = tmp_path / "enc"
    result = train_encoder(tiny_config(tiny_dataset, out, algo, steps=30, lr=1e-3))
    curve = losses(out)
    assert len(curve) == 30 and all(np.isfinite(curve))
    assert np.mean(curve[-5:]) < np.mean(curve[:5])
    # strict round trip: the saved file is the bare backbone, loaded with exact keys
    backbone, spec, manifest = load_encoder(out)
    trained = result.method.backbone.state_dict()
    saved = torch.load(out / "backbone.pt", weights_only=True)
    assert set(saved) == set(trained) and not any(k.startswith(("online.", "module.")) for k in saved)
    for k, v in backbone.state_dict().items():
        assert torch.equal(v, trained[k]), k
    assert spec.algo == algo and manifest["method"]["options"] == result.method.resolved_options()


def test_manifest_records_spec_split_curve_validation_and_provenance(tiny_dataset, tmp_path):
    out = tmp_path / "enc"
    result = train_encoder(tiny_config(tiny_dataset, out, "byol", epochs=2, steps=None))
    manifest = read_manifest(out, "encoder", ENCODER.readable)
    ds = Dataset.open(tiny_dataset)
    spe = (3 * 16) // 8
    cfg = manifest["config"]
    assert cfg["episodes"] == [0, 1, 2] and cfg["val_episodes"] == [3]  # last 20% held out
    assert cfg["steps"] == 2 * spe and cfg["epochs"] == 2 and cfg["precision"] == "fp32"
    spec = manifest["spec"]
    assert spec["arch"] == "small" and spec["image_size"] == 32 and spec["feature_dim"] == 128
    assert spec["cameras"] == ["cam_1"] and spec["channel_order"] == "RGB"
    assert spec["camera_preprocess"]["cam_1"]["height"] == 32
    # normalisation statistics from the training episodes' frames only
    train = np.asarray(ds.images("cam_1")[ds.rows([0, 1, 2])], dtype=np.float64) / 255
    assert spec["mean"] == pytest.approx(train.reshape(-1, 3).mean(0).tolist(), rel=1e-9)
    assert spec["std"] == pytest.approx(train.reshape(-1, 3).std(0).tolist(), rel=1e-6)
    # one validation per epoch, each next to the untrained encoder's figure
    val = json.loads((out / "curve.json").read_text())["validation"]
    assert [v["step"] for v in val] == [spe, 2 * spe]
    base = manifest["validation"]["baseline"]
    assert base["encoder"] == "random-init" and base["num_train"] == 48 and base["num_queries"] == 16
    assert all(v["baseline_mse_at_k"] == base["mse_at_k"] for v in val)
    assert manifest["validation"]["last"]["mse_at_k"] == val[-1]["mse_at_k"]
    header, *rows = (out / "curve.csv").read_text().splitlines()
    assert header.split(",")[:3] == ["step", "epoch", "loss"] and len(rows) == 2 * spe
    assert rows[spe - 1].split(",")[5] != "" and rows[0].split(",")[5] == ""  # val at epoch ends
    prov = manifest["provenance"]["inputs"]["dataset"]
    assert prov["sha256"] == sha256_file(tiny_dataset / "manifest.json")
    assert result.validation["last"]["step"] == 2 * spe
    assert not (tmp_path / "enc.ckpt").exists()


def test_only_training_episodes_reach_the_encoder(tiny_dataset, tmp_path, monkeypatch):
    seen = []
    original = trainer_module.BatchAugment.__call__

    def spy(self, images, gen):
        seen.append(images.clone())
        return original(self, images, gen)

    monkeypatch.setattr(trainer_module.BatchAugment, "__call__", spy)
    train_encoder(tiny_config(tiny_dataset, tmp_path / "enc", "simclr", steps=6,
                              episodes=[1, 3], val_episodes=[0]))
    ds = Dataset.open(tiny_dataset)
    frames = np.asarray(ds.images("cam_1"))
    allowed = {frames[r].tobytes() for r in ds.rows([1, 3])}
    batches = torch.cat(seen).numpy()
    assert len(batches) == 6 * 2 * 8  # two views per step
    assert all(img.tobytes() in allowed for img in batches)


def test_several_cameras_are_pooled_as_samples_and_concatenated_for_validation(tmp_path):
    ds = make_dataset(tmp_path / "ds2", episodes=3, frames=10, size=32, cameras=("left", "right"))
    out = tmp_path / "enc"
    result = train_encoder(tiny_config(ds.path, out, "vicreg", steps=3, batch_size=16,
                                       precision="bf16", channels_last=True))
    manifest = read_manifest(out, "encoder", ENCODER.readable)
    assert manifest["spec"]["cameras"] == ["left", "right"]
    assert manifest["training"]["num_samples"] == 2 * 20  # 2 training episodes x 2 cameras
    assert result.validation["baseline"]["num_train"] == 20  # one (concatenated) row per frame
    assert manifest["config"]["precision"] == "bf16"
    backbone, spec, _ = load_encoder(out)  # saved contiguous, fp32, loads strictly
    assert all(v.dtype != torch.bfloat16 for v in backbone.state_dict().values())


def test_same_seed_same_weights_other_seed_other_weights(tiny_dataset, tmp_path):
    runs = [train_encoder(tiny_config(tiny_dataset, tmp_path / f"e{i}", "mocov3", steps=3, seed=s,
                                      val_episodes=[], augment="vinn"))
            for i, s in enumerate((7, 7, 8))]
    a, b, c = (r.method.state_dict() for r in runs)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a if a[k].is_floating_point())


def test_embed_matches_a_direct_forward_and_restores_the_mode(tiny_dataset, tmp_path):
    out = tmp_path / "enc"
    train_encoder(tiny_config(tiny_dataset, out, "simclr", steps=2))
    backbone, spec, _ = load_encoder(out)
    backbone.train()
    frames = np.array(Dataset.open(tiny_dataset).images("cam_1")[:10])
    a = embed(backbone, spec, frames, batch_size=3)
    b = embed(backbone, spec, torch.from_numpy(frames), batch_size=10)
    assert backbone.training and a.shape == (10, spec.feature_dim) and a.dtype == np.float32
    from holodex_cli.imageops import to_model_input

    backbone.eval()
    with torch.no_grad():
        direct = backbone(to_model_input(torch.from_numpy(frames), spec.image_size, spec.mean, spec.std))
    np.testing.assert_allclose(a, direct.numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_a_dataset_without_a_held_out_episode_trains_with_a_warning(tmp_path, caplog):
    ds = make_dataset(tmp_path / "one", episodes=1, frames=12, size=32)
    with caplog.at_level("WARNING"):
        result = train_encoder(tiny_config(ds.path, tmp_path / "enc", "byol", steps=2, batch_size=8))
    assert result.steps == 2
    lines = [r.getMessage() for r in caplog.records if "no held-out episode" in r.getMessage()]
    assert lines == [f"{ds.path}: no held-out episode (the dataset has 1); training goes on without "
                     "validation figures, so nothing shows whether the encoder helps: record more "
                     "demos, or hold some out with `val_episodes`"]
    caplog.clear()
    with caplog.at_level("WARNING"):
        two = make_dataset(tmp_path / "two", episodes=2, frames=12, size=32)
        train_encoder(tiny_config(two.path, tmp_path / "enc2", "byol", steps=2, batch_size=8))
        # none held out on purpose (a sweep holds its test episodes out itself): no warning
        train_encoder(tiny_config(two.path, tmp_path / "enc3", "byol", steps=2, batch_size=8,
                                  val_episodes=[]))
    assert not [r for r in caplog.records if "no held-out episode" in r.getMessage()]
