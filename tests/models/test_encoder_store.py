"""The encoder store: save then load round trip, and a loader that checks its own hash."""

import pytest
import torch

from holodex_cli.errors import InputError, IntegrityError
from holodex_cli.models.backbones import build_backbone
from holodex_cli.models.encoder_store import EncoderSpec, load_encoder, save_encoder


def _saved(tmp_path):
    torch.manual_seed(0)
    net = build_backbone("small")
    spec = EncoderSpec(arch="small", image_size=32, feature_dim=net.feature_dim, cameras=["cam_1"],
                       mean=[0.5] * 3, std=[0.25] * 3, algo="byol")
    save_encoder(tmp_path / "enc", net, spec)
    return tmp_path / "enc", net, spec


def test_round_trip(tmp_path):
    path, net, spec = _saved(tmp_path)
    loaded, got, manifest = load_encoder(path)
    assert got == spec and manifest["kind"] == "encoder" and len(manifest["weights_sha256"]) == 64
    for k, v in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k


def test_altered_weights_are_refused_before_they_are_loaded(tmp_path, monkeypatch):
    path, _, _ = _saved(tmp_path)
    with open(path / "backbone.pt", "r+b") as f:
        f.seek(-8, 2)
        f.write(b"\x00" * 8)

    def no_load(*a, **k):  # the hash check comes first: altered bytes are never unpickled
        raise AssertionError("torch.load was reached")

    monkeypatch.setattr(torch, "load", no_load)
    with pytest.raises(IntegrityError, match="backbone.pt does not match the sha256 in its manifest"):
        load_encoder(path)


def test_missing_weights_or_hash(tmp_path):
    import json

    path, _, _ = _saved(tmp_path)
    m = json.loads((path / "manifest.json").read_text())
    del m["weights_sha256"]
    (path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match="manifest has no 'weights_sha256'; retrain the encoder"):
        load_encoder(path)
    path2, _, _ = _saved(tmp_path / "b")
    (path2 / "backbone.pt").unlink()
    with pytest.raises(InputError, match="encoder is missing backbone.pt"):
        load_encoder(path2)
