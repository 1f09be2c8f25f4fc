import pytest
import torch

from holodex_cli.errors import UsageError
from holodex_cli.imageops import to_model_input
from holodex_cli.models.augment import (AugmentConfig, BatchAugment, blur_kernel_size, hsv_to_rgb,
                                        rgb_to_hsv)

MEAN, STD = [0.4, 0.5, 0.6], [0.2, 0.25, 0.3]


def images(n=16, size=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, size, size, 3), dtype=torch.uint8, generator=g)


def test_parameters_differ_per_sample():
    aug = BatchAugment("vinn", MEAN, STD, 24)
    p = aug.sample(64, torch.Generator().manual_seed(0), "cpu")
    for name in ("brightness", "contrast", "saturation", "hue", "sigma"):
        assert p[name].shape == (64,)
        assert p[name].unique().numel() == 64, name  # continuous draws: all distinct
    for name in ("crop_w", "crop_h", "crop_x", "crop_y"):  # a crop as wide as the image repeats 1 / 0
        assert p[name].shape == (64,) and p[name].unique().numel() > 48, name
    for name in ("jitter", "grayscale", "blur"):  # p=0.2 each: some but not all samples
        assert 0 < int(p[name].sum()) < 64, name
    area = p["crop_w"] * p["crop_h"]
    assert ((area >= 0.6 - 1e-6) & (area <= 1 + 1e-6)).all()
    ratio = p["crop_w"] / p["crop_h"]
    assert ((ratio >= 3 / 4 - 1e-5) & (ratio <= 4 / 3 + 1e-5)).all()
    assert (p["crop_x"] + p["crop_w"] <= 1 + 1e-6).all() and (p["crop_y"] + p["crop_h"] <= 1 + 1e-6).all()


def test_each_op_changes_only_the_samples_it_was_drawn_for():
    x = images()
    aug = BatchAugment("holodex", MEAN, STD, 24)
    plain = to_model_input(x, None, MEAN, STD)
    p = aug.sample(len(x), torch.Generator().manual_seed(1), "cpu")
    out = aug.apply(x, p)
    touched = p["jitter"] | p["grayscale"] | p["blur"]
    assert touched.any() and (~touched).any()
    assert torch.allclose(out[~touched], plain[~touched], atol=1e-5)
    diff = (out - plain).abs().flatten(1).amax(dim=1)
    assert (diff[touched] > 1e-3).all()
    gray = p["grayscale"] & ~p["blur"]
    if gray.any():  # grayscale samples: equal channels before normalisation
        raw = out[gray] * torch.tensor(STD).view(1, 3, 1, 1) + torch.tensor(MEAN).view(1, 3, 1, 1)
        assert torch.allclose(raw[:, 0], raw[:, 1], atol=1e-5) and torch.allclose(raw[:, 1], raw[:, 2], atol=1e-5)


def test_same_seed_same_views_and_two_views_differ():
    x = images()
    aug = BatchAugment("vinn", MEAN, STD, 24)
    a1 = aug(x, torch.Generator().manual_seed(5))
    a2 = aug(x, torch.Generator().manual_seed(5))
    assert torch.equal(a1, a2)
    g = torch.Generator().manual_seed(5)
    v1, v2 = aug(x, g), aug(x, g)
    assert not torch.allclose(v1, v2)
    assert v1.shape == (16, 3, 24, 24) and v1.dtype == torch.float32


def test_full_frame_crop_is_the_identity():
    x = images(4)
    aug = BatchAugment(AugmentConfig(crop_scale=(1.0, 1.0), crop_ratio=(1.0, 1.0), jitter_p=0,
                                     grayscale_p=0, blur_p=0), MEAN, STD, 24)
    out = aug(x, torch.Generator().manual_seed(0))
    assert torch.allclose(out, to_model_input(x, None, MEAN, STD), atol=1e-4)


def test_crop_magnifies_a_known_region():
    # left half black, right half white: a crop of the right half must be all white
    x = torch.zeros(1, 24, 24, 3, dtype=torch.uint8)
    x[:, :, 12:] = 255
    aug = BatchAugment("none", [0, 0, 0], [1, 1, 1], 24)
    p = aug.sample(1, torch.Generator().manual_seed(0), "cpu")
    p.update(crop_w=torch.tensor([0.5]), crop_h=torch.tensor([1.0]), crop_x=torch.tensor([0.5]),
             crop_y=torch.tensor([0.0]))
    out = aug.apply(x, p)
    # output pixel 0 samples at input x = 12.25: 3/4 of the way into the first white pixel
    assert torch.allclose(out[..., 1:], torch.ones_like(out[..., 1:]), atol=1e-5)
    assert torch.allclose(out[..., 0], torch.full_like(out[..., 0], 0.75), atol=1e-5)


def test_hsv_round_trip_and_hue_shift():
    x = torch.rand(5, 3, 8, 8)
    assert torch.allclose(hsv_to_rgb(rgb_to_hsv(x)), x, atol=1e-5)
    red = torch.tensor([1.0, 0.0, 0.0]).view(1, 3, 1, 1)
    one = torch.ones(1)
    green = BatchAugment.color_jitter(red, one, one, one, torch.tensor([1 / 3]))
    assert torch.allclose(green.flatten(), torch.tensor([0.0, 1.0, 0.0]), atol=1e-5)


def test_blur_keeps_a_flat_image_and_smooths_an_edge():
    aug = BatchAugment("holodex", MEAN, STD, 32)
    assert blur_kernel_size(32) == 3 and blur_kernel_size(96) == 11 and blur_kernel_size(128) == 13
    flat = torch.full((2, 3, 32, 32), 0.3)
    assert torch.allclose(aug.blur(flat, torch.tensor([0.5, 2.0])), flat, atol=1e-6)
    edge = torch.zeros(1, 3, 32, 32)
    edge[..., 16:] = 1.0
    out = aug.blur(edge, torch.tensor([1.5]))
    assert 0.0 < out[0, 0, 0, 15].item() < 0.5 < out[0, 0, 0, 16].item() < 1.0


def test_unknown_preset():
    with pytest.raises(UsageError, match="unknown augmentation preset 'crop'; choose one of holodex, vinn"):
        BatchAugment("crop", MEAN, STD, 24)



def test_the_dense_gpu_path_gives_the_same_views():
    # on a GPU every op runs on the whole batch and is blended in by mask (no host sync)
    x = images(12, seed=3)
    aug = BatchAugment("vinn", MEAN, STD, 24)
    p = aug.sample(len(x), torch.Generator().manual_seed(2), "cpu")
    assert torch.allclose(aug.apply(x, p, dense=True), aug.apply(x, p, dense=False), atol=1e-5)


def test_channel_shuffle_reorders_the_colours_of_every_chosen_sample():
    """shuffle_p 1: each sample gets one of the five other channel orders, pixel values kept."""
    aug = BatchAugment(AugmentConfig(jitter_p=0, grayscale_p=0, blur_p=0, shuffle_p=1.0),
                       mean=[0, 0, 0], std=[1, 1, 1], image_size=4)
    img = torch.zeros(64, 4, 4, 3, dtype=torch.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 10, 100, 200
    out = aug(img, torch.Generator().manual_seed(0))
    colours = {tuple(round(float(v) * 255) for v in out[i, :, 0, 0]) for i in range(64)}
    assert colours <= {(10, 200, 100), (100, 10, 200), (100, 200, 10), (200, 10, 100), (200, 100, 10)}
    assert len(colours) == 5  # every other order occurs
    assert torch.equal(out, out[:, :, :1, :1].expand_as(out))  # a permutation, nothing mixed


def test_presets_without_channel_shuffle_draw_exactly_as_before():
    """The shuffle's random draws come last and only when it is on, so a seeded run of the other
    presets is unchanged by its existence."""
    plain = BatchAugment("vinn", [0.5] * 3, [0.25] * 3, 16).sample(8, torch.Generator().manual_seed(3), "cpu")
    shuffled = BatchAugment("vinn-shuffle", [0.5] * 3, [0.25] * 3, 16).sample(
        8, torch.Generator().manual_seed(3), "cpu")
    assert "shuffle" not in plain and "shuffle" in shuffled
    assert all(torch.equal(plain[k], shuffled[k]) for k in plain)
