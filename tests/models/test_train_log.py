"""train-encoder --tensorboard: the curve as TensorBoard event files, live beside the output and
kept in it; the same figures as curve.json; a resumed run adds to them."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from holodex_cli.models.trainer import train_encoder
from tests.models.conftest import replace, tiny_config

pytest.importorskip("tensorboard")
REPO = Path(__file__).resolve().parents[2]


def _scalars(directory: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(directory))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_event_files_hold_the_curve(tiny_dataset, tmp_path):
    out = tmp_path / "enc"
    train_encoder(tiny_config(tiny_dataset, out, "byol", steps=4, tensorboard=True))
    curve = json.loads((out / "curve.json").read_text())
    got = _scalars(out / "tensorboard")
    assert [s for s, _ in got["train/loss"]] == [r["step"] for r in curve["train"]]
    assert [v for _, v in got["train/loss"]] == pytest.approx([r["loss"] for r in curve["train"]], rel=1e-6)
    assert {"train/lr", "train/images_per_s", "train/epoch", "validation/held_out_mse",
            "validation/untrained_encoder", "validation/mean_action"} <= set(got)
    assert [s for s, _ in got["validation/held_out_mse"]] == [r["step"] for r in curve["validation"]]
    assert not (tmp_path / "enc.ckpt").exists()  # the live copy goes with the checkpoints


def test_off_by_default_and_a_resumed_run_adds_to_the_events(tiny_dataset, tmp_path):
    out = tmp_path / "plain"
    train_encoder(tiny_config(tiny_dataset, out, "byol", steps=2))
    assert not (out / "tensorboard").exists()

    out = tmp_path / "resumed"
    cfg = tiny_config(tiny_dataset, out, "byol", steps=6, checkpoint_every=3, tensorboard=True)

    class Stop(Exception):
        pass

    from holodex_cli.models import trainer

    real = trainer._Run._checkpoint

    def stop_after_first(self, steps_done):
        real(self, steps_done)
        raise Stop

    trainer._Run._checkpoint = stop_after_first
    try:
        with pytest.raises(Stop):
            train_encoder(cfg)
    finally:
        trainer._Run._checkpoint = real
    live = tmp_path / "resumed.ckpt" / "tensorboard"
    assert [s for s, _ in _scalars(live)["train/loss"]] == [1, 2, 3]  # readable while it runs
    train_encoder(replace(cfg, resume=True))
    steps = [s for s, _ in _scalars(out / "tensorboard")["train/loss"]]
    assert steps == [1, 2, 3, 4, 5, 6] and len(list((out / "tensorboard").iterdir())) == 2


def test_without_tensorboard_installed_one_line_names_the_extra(tiny_dataset, tmp_path):
    code = ("import sys\nsys.modules['tensorboard'] = None\n"
            "from holodex_cli.cli import main\n"
            f"main(['train-encoder', {str(tiny_dataset)!r}, '--out', {str(tmp_path / 'e')!r}, "
            "'--steps', '1', '--batch-size', '8', '--tensorboard'])\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 3, res.stderr[-2000:]
    assert res.stderr.strip().splitlines()[-1] == (
        'error: holodex train-encoder needs tensorboard, which is not installed: '
        'pip install "holodex-vinn[logs]"')
    assert not (tmp_path / "e").exists() and not (tmp_path / "e.ckpt").exists()
