"""``channel_stats``: the one set of input-normalisation statistics (encoder, BC, random-init)."""

import numpy as np
import torch

from holodex_cli.models.bc import RowView
from holodex_cli.models.frames import channel_stats


def _frames(n, value_per_channel):
    out = np.zeros((n, 4, 4, 3), dtype=np.uint8)
    out[...] = np.asarray(value_per_channel, dtype=np.uint8)
    return out


def test_known_frames_give_their_mean_and_std():
    frames = np.concatenate([_frames(3, (0, 255, 51)), _frames(3, (255, 255, 153))])
    mean, std = channel_stats(frames)
    np.testing.assert_allclose(mean, [0.5, 1.0, 0.4], atol=1e-12)
    # channel 0: half 0, half 1 -> std 0.5; channel 1 is flat: the floor of one grey level
    np.testing.assert_allclose(std, [0.5, 1 / 255, 0.2], atol=1e-12)


def test_cameras_are_pooled_and_arrays_tensors_and_row_views_agree():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (20, 8, 8, 3), dtype=np.uint8)
    b = rng.integers(0, 128, (10, 8, 8, 3), dtype=np.uint8)
    pooled = channel_stats({"a": a, "b": b})
    np.testing.assert_allclose(pooled[0], np.concatenate([a, b]).reshape(-1, 3).mean(0) / 255)
    np.testing.assert_allclose(pooled[1], np.concatenate([a, b]).reshape(-1, 3).std(0) / 255)
    assert channel_stats(torch.from_numpy(a)) == channel_stats(a)
    assert channel_stats(RowView(a, np.arange(5, 15))) == channel_stats(a[5:15])


def test_a_sample_is_drawn_per_camera_with_the_seed():
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, (50, 8, 8, 3), dtype=np.uint8)
    one, again, other = (channel_stats({"a": a}, sample=10, seed=s) for s in (3, 3, 4))
    assert one == again and one != other
    rows = np.sort(np.random.default_rng(3).choice(50, size=10, replace=False))
    np.testing.assert_allclose(one[0], a[rows].reshape(-1, 3).mean(0) / 255)
    assert channel_stats(a, sample=500) == channel_stats(a)  # a sample above N takes every frame


def test_large_frames_are_summed_in_chunks_exactly(monkeypatch):
    from holodex_cli.models import frames as module

    rng = np.random.default_rng(2)
    a = rng.integers(0, 256, (9, 16, 16, 3), dtype=np.uint8)
    whole = channel_stats(a)
    monkeypatch.setattr(module, "_STATS_CHUNK_PIXELS", 300)  # one frame per chunk
    np.testing.assert_allclose(channel_stats(a), whole, rtol=1e-12)
