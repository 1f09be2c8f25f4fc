"""train-policy --policy bc|bc-rep: holodex's baselines as a command, with checkpoints and resume."""

from __future__ import annotations

import numpy as np
import pytest

from holodex_cli.errors import UsageError
from holodex_cli.peers.baselines import BaselineConfig, train_baseline
from tests.commands.cli import run as run_cli
from tests.peers.interrupt import Stop, stop_after
from tests.synthetic import make_dataset


def run(argv, capsys):
    code, out, err = run_cli(capsys, *argv)
    return code, " ".join(out.split()), " ".join(err.split())


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("bl") / "ds", episodes=3, frames=10, cameras=("cam_1",), size=32)


def _act(bundle, dataset):
    from holodex_cli.runtime import Policy

    policy = Policy.load(bundle)
    return policy.act({"cam_1": np.asarray(dataset.images("cam_1")[0])}, np.asarray(dataset.states[0]))


def test_bc_trains_into_a_bundle_the_runtime_loads(dataset, tmp_path, capsys):
    code, out, err = run(["train-policy", dataset.path, "--policy", "bc", "--out", tmp_path / "bc", "--steps", "6",
                          "--image-size", "32", "--episodes", "0-1"], capsys)
    assert code == 0, err
    assert "trained bc for 6 steps on 20 frames of 2 episodes" in out
    action = _act(tmp_path / "bc", dataset)
    assert action.shape == (16,) and np.isfinite(action).all()
    assert not (tmp_path / "bc.ckpt").exists()


def test_bc_rep_reads_a_frozen_encoder(dataset, tmp_path, capsys):
    code, _, err = run(["train-encoder", dataset.path, "--out", tmp_path / "enc", "--steps", "2",
                        "--image-size", "32", "--batch-size", "8"], capsys)
    assert code == 0, err
    code, out, err = run(["train-policy", dataset.path, "--policy", "bc-rep", "--encoder", tmp_path / "enc",
                          "--out", tmp_path / "rep", "--steps", "5"], capsys)
    assert code == 0, err
    assert _act(tmp_path / "rep", dataset).shape == (16,)


@pytest.mark.parametrize("argv, message", [
    (["--policy", "bc-rep"], "bc-rep trains a head on a frozen encoder"),
    (["--policy", "bc", "--encoder", "x"], "bc trains its own encoder end to end"),
    (["--policy", "bc", "--episodes", "7"], "`episodes` [7] are not in the dataset (it has 3)"),
    (["--policy", "act", "--use-state"], "--encoder and --use-state are for bc / bc-rep, not act"),
])
def test_bad_requests_are_one_line_and_write_nothing(dataset, tmp_path, capsys, argv, message):
    code, _, err = run(["train-policy", dataset.path, "--out", tmp_path / "p", *argv], capsys)
    assert code == 3 and message in err and not (tmp_path / "p").exists()


def test_an_interrupted_baseline_resumes_bit_for_bit(dataset, tmp_path):
    def config(out, **kw):
        return BaselineConfig(dataset=str(dataset.path), out=str(out), policy="bc", checkpoint_every=3,
                              bc={"steps": 8, "image_size": 32, "batch_size": 8, "arch": "small"}, **kw)

    train_baseline(config(tmp_path / "whole"))
    with pytest.raises(Stop):
        train_baseline(config(tmp_path / "cut"), progress=stop_after(4))
    assert not (tmp_path / "cut").exists() and (tmp_path / "cut.ckpt").is_dir()
    with pytest.raises(UsageError, match="options differ from the checkpointed run"):
        train_baseline(BaselineConfig(dataset=str(dataset.path), out=str(tmp_path / "cut"), policy="bc",
                                      checkpoint_every=3, resume=True,
                                      bc={"steps": 9, "image_size": 32, "batch_size": 8, "arch": "small"}))
    summary = train_baseline(config(tmp_path / "cut", resume=True))
    assert summary["steps"] == 8
    np.testing.assert_array_equal(_act(tmp_path / "whole", dataset), _act(tmp_path / "cut", dataset))
