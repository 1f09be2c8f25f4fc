import numpy as np
import pytest
import torch

from holodex_cli.errors import UsageError
from holodex_cli.models.backbones import build_backbone
from holodex_cli.models.bc import BCConfig, BCData, BCNet, bc_data, predict_bc, train_bc
from holodex_cli.models.encoder_store import EncoderSpec
from tests.synthetic import make_dataset


def _toy(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=3, frames=16, size=32, state_dim=4)
    return ds, bc_data(ds, ds.rows(), ["cam_1"])


def test_bc_data_targets_are_future_minus_current(tmp_path):
    ds, data = _toy(tmp_path)
    s = np.asarray(ds.states)
    np.testing.assert_allclose(data.actions[0], s[1] - s[0])
    last = ds.episodes[0].stop - 1  # clamped inside its own episode: zero action
    np.testing.assert_allclose(data.actions[last], 0.0)


def test_bc_learns_a_toy(tmp_path):
    _, data = _toy(tmp_path)
    cfg = BCConfig(arch="small", image_size=32, steps=120, batch_size=16, lr=2e-3, seed=0)
    model = train_bc(data, cfg)
    losses = [c["loss"] for c in model.curve]
    assert len(losses) == 120
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:10])
    pred = predict_bc(model, data.images, data.states)
    z = lambda a: (a - data.actions.mean(0)) / data.actions.std(0)  # noqa: E731
    mse = float(np.mean((z(pred) - z(data.actions)) ** 2))
    assert mse < 0.5  # well below the mean predictor's 1.0


def test_bc_is_deterministic_given_seed(tmp_path):
    _, data = _toy(tmp_path)
    cfg = BCConfig(arch="small", image_size=32, steps=5, batch_size=8, seed=3)
    a, b = train_bc(data, cfg), train_bc(data, cfg)
    assert [c["loss"] for c in a.curve] == [c["loss"] for c in b.curve]


def test_bc_rep_keeps_encoder_frozen_and_in_eval_mode(tmp_path):
    _, data = _toy(tmp_path)
    torch.manual_seed(0)
    encoder = build_backbone("small")
    # give BN non-trivial running stats, then freeze
    encoder.train()
    with torch.no_grad():
        encoder(torch.randn(8, 3, 32, 32))
    encoder.eval()
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    spec = EncoderSpec(arch="small", image_size=32, feature_dim=encoder.feature_dim,
                       cameras=["cam_1"], mean=[0.5] * 3, std=[0.25] * 3, algo="byol")
    cfg = BCConfig(steps=40, batch_size=16, lr=2e-3)
    model = train_bc(data, cfg, encoder=encoder, encoder_spec=spec)
    assert model.frozen_encoder and model.encoder_algo == "byol"
    after = model.net.encoder.state_dict()
    for k, v in before.items():
        assert torch.equal(v, after[k]), f"frozen encoder changed: {k}"
    model.net.train()
    assert model.net.training and not model.net.encoder.training
    assert all(not p.requires_grad for p in model.net.encoder.parameters())
    losses = [c["loss"] for c in model.curve]
    assert np.mean(losses[-10:]) < np.mean(losses[:5])


def test_bc_rep_on_precomputed_features_matches_encoder_path(tmp_path):
    _, data = _toy(tmp_path)
    torch.manual_seed(1)
    encoder = build_backbone("small").eval()
    spec = EncoderSpec(arch="small", image_size=32, feature_dim=encoder.feature_dim,
                       cameras=["cam_1"], mean=[0.5] * 3, std=[0.25] * 3, algo="simclr")
    cfg = BCConfig(steps=10, batch_size=8, seed=2)
    direct = train_bc(data, cfg, encoder=encoder, encoder_spec=spec)
    net = BCNet(encoder, 1, data.states.shape[1], frozen_encoder=True)
    from holodex_cli.models.bc import embed_frames

    feats = embed_frames(net, data.images, ["cam_1"], 32, spec.mean, spec.std)
    cached = train_bc(data, cfg, encoder=encoder, encoder_spec=spec, features=feats)
    np.testing.assert_allclose([c["loss"] for c in direct.curve],
                               [c["loss"] for c in cached.curve], rtol=1e-4)
    a = predict_bc(direct, data.images, data.states)
    b = predict_bc(cached, data.images, data.states, features=feats)
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_empty_training_set_is_a_clear_error():
    with pytest.raises(UsageError, match="training set is empty"):
        BCData(images={"cam_1": np.zeros((0, 8, 8, 3), np.uint8)},
               states=np.zeros((0, 4), np.float32), actions=np.zeros((0, 4), np.float32))


@pytest.mark.parametrize("changes, message", [
    (dict(steps=0), "^`steps` must be >= 1, got 0$"),
    (dict(epochs=0.0), "^`epochs` must be > 0, got 0.0$"),
    (dict(batch_size=0), "^`batch_size` must be >= 1, got 0$"),
    (dict(num_layers=-1), "^`num_layers` must be >= 0, got -1$"),
    (dict(image_size=8), "^`image_size` must be >= 16, got 8$"),
    (dict(lr=0.0), "^`lr` must be > 0, got 0.0$"),
])
def test_bc_config_validates_itself_by_field(changes, message):
    from holodex_cli.errors import UsageError
    from holodex_cli.models.bc import BCConfig

    with pytest.raises(UsageError, match=message):
        BCConfig(**changes).validate()
    assert BCConfig(steps=0, epochs=1.5).validate().epochs == 1.5  # epochs replace steps
