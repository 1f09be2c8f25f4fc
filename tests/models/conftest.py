"""Shared fixtures for the encoder-training tests: tiny datasets and configs that run in seconds."""

import dataclasses

import pytest
import torch

from holodex_cli.models.train_config import TrainConfig
from tests.synthetic import make_dataset

# Small heads for every method, so that a step of the small CNN at 32 px takes milliseconds.
TINY_HEADS = {
    "byol": {"proj_hidden_dim": 32, "proj_dim": 16, "pred_hidden_dim": 32},
    "simclr": {"proj_hidden_dim": 32, "proj_dim": 16},
    "vicreg": {"proj_hidden_dim": 32, "proj_dim": 32},
    "mocov3": {"proj_hidden_dim": 32, "proj_dim": 16, "pred_hidden_dim": 32},
}


@pytest.fixture(autouse=True)
def one_thread():
    # one OpenMP thread: on shared CI cores a second thread makes tiny ops wait at barriers
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """4 episodes x 16 frames, 32 px, one camera (3 training episodes, 1 held out)."""
    path = tmp_path_factory.mktemp("ds") / "tiny"
    make_dataset(path, episodes=4, frames=16, size=32, seed=3)
    return path


def tiny_config(dataset, out, algo="byol", **overrides) -> TrainConfig:
    base = dict(dataset=str(dataset), out=str(out), algo=algo, backbone="small", image_size=32,
                steps=6, batch_size=8, device="cpu", precision="fp32", channels_last=False,
                log_every=1, checkpoint_every=0, num_threads=1, seed=0,
                method_options=dict(TINY_HEADS.get(algo, {})))
    base.update(overrides)
    return TrainConfig(**base)


def replace(config: TrainConfig, **changes) -> TrainConfig:
    return dataclasses.replace(config, **changes)
