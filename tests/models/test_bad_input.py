import json
import shutil

import pytest
import torch

from holodex_cli.errors import (EXIT_INPUT, EXIT_TRAINING, EXIT_USAGE, FormatVersionError,
                                InputError, OutputExistsError, TrainingError, UsageError)
from holodex_cli.models.backbones import SmallCNN
from holodex_cli.models.checkpoint import checkpoint_dir
from holodex_cli.models.ssl import simclr as simclr_module
from holodex_cli.models.trainer import train_encoder
from tests.models.conftest import tiny_config


def test_a_camera_the_dataset_lacks(tiny_dataset, tmp_path):
    with pytest.raises(UsageError, match=r"dataset has no camera 'wrist'; cameras: cam_1"):
        train_encoder(tiny_config(tiny_dataset, tmp_path / "e", cameras=["wrist"]))


def test_a_batch_larger_than_the_data(tiny_dataset, tmp_path):
    with pytest.raises(UsageError, match=r"`batch_size` 100 is larger than the 48 training frames "
                                         r"\(episodes 0,1,2, 1 camera\(s\)\); lower `batch_size`"):
        train_encoder(tiny_config(tiny_dataset, tmp_path / "e", batch_size=100))


def test_a_dataset_of_another_format_version(tiny_dataset, tmp_path):
    bad = tmp_path / "old"
    shutil.copytree(tiny_dataset, bad)
    manifest = json.loads((bad / "manifest.json").read_text())
    manifest["format_version"] = 99
    (bad / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(FormatVersionError, match=r"dataset format version 99 is not supported"):
        train_encoder(tiny_config(bad, tmp_path / "e"))


def test_a_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(tiny_dataset, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = simclr_module.nt_xent_loss

    def diverging(z1, z2, temperature=0.2):
        calls["n"] += 1
        loss = real(z1, z2, temperature)
        return loss * float("nan") if calls["n"] == 5 else loss

    monkeypatch.setattr(simclr_module, "nt_xent_loss", diverging)
    cfg = tiny_config(tiny_dataset, tmp_path / "enc", "simclr", steps=8, checkpoint_every=2)
    with pytest.raises(TrainingError, match=r"loss is nan at step 5; training stopped, nothing was "
                                            r"written to .*enc; the last good checkpoint is "
                                            r".*step_00000004\.pt; `resume` continues from it"):
        train_encoder(cfg)
    assert not (tmp_path / "enc").exists()
    kept = torch.load(checkpoint_dir(cfg.out) / "step_00000004.pt", weights_only=False)
    assert kept["step"] == 4 and all(torch.isfinite(v).all() for v in kept["method"].values()
                                     if v.is_floating_point())


def test_pretrained_weights_with_mismatched_keys_are_named(tiny_dataset, tmp_path):
    wrapped = {f"module.{k}": v for k, v in SmallCNN().state_dict().items()}
    path = tmp_path / "wrapped.pt"
    torch.save(wrapped, path)
    with pytest.raises(InputError, match=r"weights do not match the backbone; missing keys: "
                                         r"features\.0\.weight.*unexpected keys: module\.features"):
        train_encoder(tiny_config(tiny_dataset, tmp_path / "e", pretrained=str(path)))
    good = tmp_path / "good.pt"
    torch.manual_seed(1)
    torch.save(SmallCNN().state_dict(), good)
    result = train_encoder(tiny_config(tiny_dataset, tmp_path / "e", steps=1, pretrained=str(good)))
    assert result.validation["baseline"]["encoder"] == "pretrained"


@pytest.mark.parametrize("changes, message", [
    ({"episodes": [0, 1], "val_episodes": [1, 3]}, r"episodes \[1\] are in both `episodes` and `val_episodes`"),
    ({"episodes": [0, 7]}, r"dataset has no episode\(s\) \[7\]"),
    ({"epochs": 2, "steps": 3}, "give either `epochs` or `steps`, not both"),
    ({"optimizer": "adagrad"}, "unknown optimizer 'adagrad'"),
    ({"algo": "swav", "method_options": {}}, "unknown algorithm 'swav'"),
    ({"backbone": "vit"}, "unknown backbone 'vit'"),
    ({"precision": "fp16"}, "fp16 needs a GPU; use bf16"),
    ({"pretrained": "/nonexistent/w.pt"}, "`pretrained`: no such file"),
])
def test_impossible_requests(tiny_dataset, tmp_path, changes, message):
    with pytest.raises(UsageError, match=message):
        train_encoder(tiny_config(tiny_dataset, tmp_path / "e", **changes))


def test_an_existing_output_needs_overwrite(tiny_dataset, tmp_path):
    (tmp_path / "e").mkdir()
    with pytest.raises(OutputExistsError, match="pass `overwrite`"):
        train_encoder(tiny_config(tiny_dataset, tmp_path / "e"))


def _cli(capsys, *args):
    from holodex_cli.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["train-encoder", *args])
    out = capsys.readouterr()
    return exit_info.value.code, out.out, out.err


def test_cli_prints_one_line_and_exits_non_zero(tiny_dataset, tmp_path, capsys):
    common = ["--backbone", "small", "--image-size", "32", "--steps", "4", "--batch-size", "8",
              "--threads", "1", "--opt", "proj_hidden_dim=16", "--opt", "proj_dim=16"]
    garbage = tmp_path / "weights.pt"
    garbage.write_text("not a state dict")
    cases = [
        (["--camera", "wrist"], EXIT_USAGE, "has no camera 'wrist'"),
        (["--batch-size", "500"], EXIT_USAGE, "--batch-size 500 is larger than the 48 training frames"),
        (["--algo", "vicreg", "--optimizer", "sgd", "--lr", "1e30"], EXIT_TRAINING, "loss is nan"),
        (["--opt", "tau=0.9"], EXIT_USAGE, "byol has no option(s) tau"),
        (["--pretrained", str(garbage)], EXIT_INPUT, "cannot read weights"),
        (["--val-episodes", "0-x"], EXIT_USAGE, "--val-episodes '0-x': expected numbers"),
    ]
    for extra, code, text in cases:
        rc, out, err = _cli(capsys, str(tiny_dataset), "--out", str(tmp_path / "enc"), *common, *extra)
        errors = [line for line in err.splitlines() if line.startswith("error:")]
        assert rc == code, (extra, err)
        assert len(errors) == 1 and text in errors[0], (extra, err)
        assert "Traceback" not in err and out == ""
    rc, out, err = _cli(capsys, str(tiny_dataset), "--out", str(tmp_path / "enc"), *common, "--json")
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["steps"] == 4 and summary["validation"]["last"]["k"] == 5
