"""The encoder's input stage: what it does to an image, that it travels with the encoder, and
that training, saving and loading keep it."""

import json

import pytest
import torch

from holodex_cli.errors import InputError, UsageError
from holodex_cli.models.backbones import INPUT_STAGES, InputStage, build_backbone, input_stage_of
from holodex_cli.models.encoder_store import EncoderSpec, load_encoder, save_encoder
from holodex_cli.models.train_config import TrainConfig
from holodex_cli.models.trainer import train_encoder
from tests.models.conftest import tiny_config


def _images(seed=0, n=4, size=16):
    return torch.randn(n, 3, size, size, generator=torch.Generator().manual_seed(seed))


def test_standardize_takes_each_images_light_out_of_every_channel():
    x = _images()
    scale, shift = torch.tensor([0.5, 2.0, 1.5]).view(1, 3, 1, 1), torch.tensor([0.3, -1.0, 0.0]).view(1, 3, 1, 1)
    stage = InputStage("standardize")
    y = stage(x)
    torch.testing.assert_close(y.mean(dim=(2, 3)), torch.zeros(4, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(y.std(dim=(2, 3), unbiased=False), torch.ones(4, 3), atol=1e-3, rtol=0)
    torch.testing.assert_close(stage(x * scale + shift), y, atol=1e-3, rtol=0)


def test_gray_is_one_standardised_luma_channel_on_all_three_inputs():
    x = _images(1)
    y = InputStage("gray")(x)
    assert y.shape == x.shape
    torch.testing.assert_close(y[:, 0], y[:, 1])
    torch.testing.assert_close(y[:, 0], y[:, 2])
    luma = 0.299 * x[:, 0] + 0.587 * x[:, 1] + 0.114 * x[:, 2]
    want = (luma - luma.mean(dim=(1, 2), keepdim=True)) / luma.std(dim=(1, 2), unbiased=False, keepdim=True)
    torch.testing.assert_close(y[:, 0], want, atol=1e-3, rtol=0)
    # a dimmer copy of the same image is the same input
    torch.testing.assert_close(InputStage("gray")(0.6 * x - 0.2), y, atol=1e-3, rtol=0)


def test_a_flat_image_stays_flat():
    y = InputStage("standardize")(torch.full((1, 3, 8, 8), 0.7))
    assert torch.isfinite(y).all() and float(y.abs().max()) < 1e-4


def test_rgb_changes_nothing_and_an_unknown_stage_names_the_choices():
    x = _images(2)
    assert torch.equal(InputStage("rgb")(x), x)
    with pytest.raises(UsageError, match="unknown input stage 'sepia'; choose one of rgb, standardize, gray"):
        build_backbone("small", "sepia")
    assert INPUT_STAGES == ("rgb", "standardize", "gray")


@pytest.mark.parametrize("arch", ["small", "small-spatial", "resnet18"])
def test_a_staged_backbone_has_the_plain_backbones_weights_and_runs_the_stage_first(arch):
    torch.manual_seed(0)
    plain = build_backbone(arch).eval()
    torch.manual_seed(0)
    staged = build_backbone(arch, "gray").eval()
    assert input_stage_of(staged) == "gray" and input_stage_of(plain) == "rgb"
    assert list(staged.state_dict()) == list(plain.state_dict())
    x = _images(3, n=2, size=32)
    with torch.no_grad():
        torch.testing.assert_close(staged(x), plain(InputStage("gray")(x)))
        # the stage is in forward, so tracing tools see it (fx folds BatchNorm before export)
        from torch.fx import symbolic_trace

        torch.testing.assert_close(symbolic_trace(staged)(x), staged(x))


def test_the_stage_is_saved_with_the_encoder_and_rebuilt_on_load(tmp_path):
    torch.manual_seed(0)
    net = build_backbone("small", "standardize")
    spec = EncoderSpec(arch="small", image_size=16, feature_dim=net.feature_dim, cameras=["cam_1"],
                       mean=[0.5] * 3, std=[0.25] * 3, algo="byol", input_stage="standardize")
    save_encoder(tmp_path / "enc", net, spec)
    loaded, got, manifest = load_encoder(tmp_path / "enc")
    assert got.input_stage == "standardize" and manifest["format_version"] == 2
    x = _images(4)
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), net.eval()(x))


def test_an_encoder_from_before_the_stage_loads_as_rgb(tmp_path):
    net = build_backbone("small")
    spec = EncoderSpec(arch="small", image_size=16, feature_dim=net.feature_dim, cameras=["cam_1"],
                       mean=[0.5] * 3, std=[0.25] * 3)
    save_encoder(tmp_path / "enc", net, spec)
    m = json.loads((tmp_path / "enc" / "manifest.json").read_text())
    del m["spec"]["input_stage"]
    m["format_version"] = 1
    (tmp_path / "enc" / "manifest.json").write_text(json.dumps(m))
    loaded, got, _ = load_encoder(tmp_path / "enc")
    assert got.input_stage == "rgb" and input_stage_of(loaded) == "rgb"


def test_an_encoder_naming_an_unknown_stage_is_refused_with_its_path(tmp_path):
    net = build_backbone("small")
    spec = EncoderSpec(arch="small", image_size=16, feature_dim=net.feature_dim, cameras=["cam_1"],
                       mean=[0.5] * 3, std=[0.25] * 3, input_stage="sepia")
    save_encoder(tmp_path / "enc", net, spec)
    with pytest.raises(InputError, match="unknown input stage 'sepia'") as e:
        load_encoder(tmp_path / "enc")
    assert e.value.path == tmp_path / "enc"


@pytest.mark.parametrize("algo", ["byol", "random"])
def test_train_encoder_trains_and_saves_through_the_stage(tiny_dataset, tmp_path, algo):
    overrides = {"input_stage": "gray"}
    if algo == "random":  # nothing to train: only the untrained encoder's own settings
        cfg = TrainConfig(dataset=str(tiny_dataset), out=str(tmp_path / "enc"), algo="random",
                          backbone="small", image_size=32, device="cpu", precision="fp32",
                          channels_last=False, num_threads=1, **overrides)
    else:
        cfg = tiny_config(tiny_dataset, tmp_path / "enc", algo, **overrides)
    train_encoder(cfg)
    loaded, spec, manifest = load_encoder(tmp_path / "enc")
    assert spec.input_stage == "gray" and manifest["config"]["input_stage"] == "gray"
    assert input_stage_of(loaded) == "gray"


def test_an_unknown_stage_is_refused_before_any_work():
    with pytest.raises(UsageError, match="unknown input stage 'hsv'"):
        TrainConfig(dataset="ds", out="enc", input_stage="hsv").validate()
