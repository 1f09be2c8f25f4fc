"""LeRobot's ACT and Diffusion Policy through train-policy and sim eval (skipped without lerobot).

Tiny models on a tiny synthetic dataset: they train, save lerobot's own folder (which lerobot
loads), carry the observation keys, shapes and action statistics of the dataset, act in the rig
end to end, and continue bit for bit after an interruption.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("lerobot")
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_DATASETS_OFFLINE"] = "1"

from holodex_cli.cli import main  # noqa: E402
from holodex_cli.peers.config import PeerConfig  # noqa: E402
from tests.commands.cli import run as run_cli  # noqa: E402
from tests.peers.interrupt import Stop, stop_after  # noqa: E402
from tests.synthetic import make_dataset  # noqa: E402

pytestmark = pytest.mark.timeout(600)
TINY = ["--steps", "4", "--batch-size", "2", "--image-size", "32", "--checkpoint-every", "0", "--threads", "1"]
OPTIONS = {"act": ["--chunk-size", "4"], "diffusion": ["--horizon", "8", "--inference-steps", "2"]}


def run(argv, capsys):
    code, out, err = run_cli(capsys, *argv)
    return code, out, " ".join(err.split())


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("peers") / "ds", episodes=3, frames=14,
                        cameras=("cam_1", "cam_2"), size=32, commands=True)


@pytest.fixture(scope="module", params=["act", "diffusion"])
def trained(request, dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param) / "pol"
    try:
        main(["train-policy", str(dataset.path), "--policy", request.param, "--out", str(out), "--json",
              *TINY, *OPTIONS[request.param]])
    except SystemExit as e:
        assert not e.code
    return request.param, out


def test_the_folder_is_lerobots_own_and_lerobot_loads_it(trained, dataset):
    kind, out = trained
    names = {p.name for p in out.iterdir()}
    assert {"config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json",
            "holodex.json", "manifest.json"} <= names
    assert not (out.parent / "pol.ckpt").exists()  # checkpoints and the export go on success
    from lerobot.policies.factory import get_policy_class

    policy = get_policy_class(kind).from_pretrained(str(out))
    feats = policy.config.input_features
    assert set(feats) == {"observation.images.cam_1", "observation.images.cam_2", "observation.state"}
    assert tuple(feats["observation.images.cam_1"].shape) == (3, 32, 32)
    assert tuple(feats["observation.state"].shape) == (16,)
    assert policy.config.push_to_hub is False and policy.config.pretrained_backbone_weights is None
    meta = json.loads((out / "holodex.json").read_text())
    assert meta["action"] == "command" and meta["joint_names"] == list(dataset.joint_names)
    assert meta["camera_shapes"] == {"cam_1": [32, 32], "cam_2": [32, 32]} and meta["rate_hz"] == 5.0


def test_the_action_statistics_are_the_datasets_next_commanded_targets(trained, dataset):
    """The post-processor un-normalises with the statistics of c[t+1] (the classic bug is a
    policy fed or read without them)."""
    from safetensors.torch import load_file

    _, out = trained
    steps = json.loads((out / "policy_postprocessor.json").read_text())["steps"]
    stats = load_file(str(out / steps[0]["state_file"]))
    want = []
    for ep in dataset.episodes:
        c = np.asarray(dataset.commands[ep.rows], np.float64)
        want.append(c[np.minimum(np.arange(len(c)) + 1, len(c) - 1)])
    want = np.concatenate(want)
    np.testing.assert_allclose(stats["action.mean"].numpy(), want.mean(axis=0), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(stats["action.std"].numpy(), want.std(axis=0), rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(stats["action.min"].numpy(), want.min(axis=0), atol=1e-5)
    np.testing.assert_allclose(stats["action.max"].numpy(), want.max(axis=0), atol=1e-5)


def test_the_runtime_acts_with_an_absolute_target_returned_as_a_step(trained, dataset):
    from holodex_cli.peers.policy import LeRobotPolicy

    _, out = trained
    policy = LeRobotPolicy(out)
    assert policy.cameras == ["cam_1", "cam_2"] and policy.joint_names == list(dataset.joint_names)
    images = {c: np.asarray(dataset.images(c)[0]) for c in policy.cameras}
    state = np.asarray(dataset.states[0], np.float64)
    policy.reset()
    actions = [policy.act(images, state) for _ in range(3)]
    assert all(a.shape == (16,) and np.isfinite(a).all() for a in actions)
    # a frame of another size is resized as the export resized it
    big = {c: np.repeat(np.repeat(images[c], 2, 0), 2, 1) for c in images}
    assert policy.act(big, state).shape == (16,)
    # the mapping: the network's normalised output is un-normalised with the action statistics
    # (a zero output is the mean commanded target under ACT's MEAN_STD, the middle of its range
    # under Diffusion's MIN_MAX) and returned as a step from the state
    import torch
    from safetensors.torch import load_file

    steps = json.loads((out / "policy_postprocessor.json").read_text())["steps"]
    stats = {k: v.numpy().astype(np.float64) for k, v in load_file(str(out / steps[0]["state_file"])).items()}
    mode = json.loads((out / "config.json").read_text())["normalization_mapping"]["ACTION"]
    zero = stats["action.mean"] if mode == "MEAN_STD" else (stats["action.min"] + stats["action.max"]) / 2
    policy.policy.select_action = lambda batch: torch.zeros(1, 16)
    for s in (state, state + 0.3):
        np.testing.assert_allclose(policy.act(images, s), zero - s, atol=1e-5)


def test_sim_eval_scores_the_folder_in_closed_loop(trained, capsys):
    _, out = trained
    code, stdout, err = run(["sim", "eval", out, "--task", "rotate", "--episodes", "1", "--seed", "5",
                             "--json"], capsys)
    assert code == 0, err
    assert stdout.lstrip().startswith("{"), stdout[:400]
    result = json.loads(stdout)
    assert result["episodes"] == 1 and result["retrieval"] is None and result["rate_hz"] == 5.0


def test_an_interrupted_run_resumes_bit_for_bit(dataset, tmp_path):
    import torch
    from safetensors.torch import load_file

    from holodex_cli.peers.train import train_peer

    def config(out, **kw):
        return PeerConfig(dataset=str(dataset.path), out=str(out), policy="act", steps=4, batch_size=2,
                          image_size=32, chunk_size=4, checkpoint_every=2, num_threads=1, **kw)

    whole = train_peer(config(tmp_path / "whole"))
    with pytest.raises(Stop):
        train_peer(config(tmp_path / "cut"), progress=stop_after(2))
    assert not (tmp_path / "cut").exists() and (tmp_path / "cut.ckpt").is_dir()
    resumed = train_peer(config(tmp_path / "cut", resume=True))
    assert resumed.steps == whole.steps == 4
    a, b = load_file(str(tmp_path / "whole" / "model.safetensors")), load_file(str(tmp_path / "cut" / "model.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_resume_with_other_options_is_refused(dataset, tmp_path, capsys):
    out = tmp_path / "p"
    code, _, err = run(["train-policy", dataset.path, "--policy", "act", "--out", out, *TINY[:-4],
                        "--checkpoint-every", "2", "--keep-checkpoints", "--chunk-size", "4"], capsys)
    assert code == 0, err
    # the final checkpoint is not written (the folder is), so keep one by stepping past it
    code, _, err = run(["train-policy", dataset.path, "--policy", "act", "--out", tmp_path / "q", *TINY[:-4],
                        "--steps", "4", "--checkpoint-every", "2", "--keep-checkpoints", "--chunk-size", "4"], capsys)
    assert code == 0, err
    code, _, err = run(["train-policy", dataset.path, "--policy", "act", "--out", tmp_path / "q", "--resume",
                        "--overwrite", "--steps", "6", "--batch-size", "3", "--image-size", "32",
                        "--chunk-size", "4"], capsys)
    assert code == 3 and "options differ from the checkpointed run" in err and "batch_size: 2 -> 3" in err


def test_a_folder_lerobot_train_wrote_on_an_export_scores_the_same_way(dataset, tmp_path, capsys):
    """The README's lerobot-train line, 2 steps: its pretrained_model/ runs in the sim, its cameras
    and joints found through train_config.json and the export's meta/holodex.json."""
    import subprocess
    import sys
    from pathlib import Path

    code, _, err = run(["export-dataset", dataset.path, "--format", "lerobot", "--images", "--action",
                        "command", "--out", tmp_path / "lr"], capsys)
    assert code == 0, err
    train = Path(sys.executable).parent / "lerobot-train"
    done = subprocess.run([str(train), "--policy.type=act", "--dataset.repo_id=local/holodex",
                           f"--dataset.root={tmp_path / 'lr'}", "--policy.push_to_hub=false",
                           "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=4",
                           "--policy.n_action_steps=4", "--policy.device=cpu", "--steps=2", "--batch_size=2",
                           "--num_workers=0", "--save_freq=2", f"--output_dir={tmp_path / 'run'}",
                           "--wandb.enable=false"], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    folder = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    code, stdout, err = run(["sim", "eval", folder, "--task", "rotate", "--episodes", "1", "--json"], capsys)
    assert code == 0, err
    result = json.loads(stdout)
    assert result["episodes"] == 1 and result["rate_hz"] == 5.0


def test_tensorboard_events_hold_the_peer_curve(dataset, tmp_path, capsys):
    """--tensorboard: the loss curve as TensorBoard events in the folder, the manifest's curve."""
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tiny = [a for a in TINY if a not in ("--steps", "4")]
    code, _, err = run(["train-policy", dataset.path, "--policy", "act", "--steps", "20", *tiny,
                        *OPTIONS["act"], "--out", tmp_path / "p", "--tensorboard"], capsys)
    assert code == 0, err
    acc = EventAccumulator(str(tmp_path / "p" / "tensorboard"))
    acc.Reload()
    curve = json.loads((tmp_path / "p" / "manifest.json").read_text())["curve"]
    assert [e.step for e in acc.Scalars("train/loss")] == [r["step"] for r in curve] == [10, 20]
    assert [e.value for e in acc.Scalars("train/loss")] == pytest.approx([r["loss"] for r in curve], rel=1e-6)
    code, _, err = run(["train-policy", dataset.path, "--policy", "bc", "--out", tmp_path / "b",
                        "--tensorboard"], capsys)
    assert code == 3 and "--tensorboard is for act / diffusion" in err and not (tmp_path / "b").exists()
