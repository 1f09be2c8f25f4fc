"""The peers' config and folder checks, which need no lerobot: bad options and unsafe folders are
one clear error each, and without the extra train-policy says what to install."""

from __future__ import annotations

import importlib.util
import json
import re

import pytest

from holodex_cli.errors import InputError, UsageError
from holodex_cli.peers.config import PeerConfig
from holodex_cli.peers.policy import check_folder, holodex_meta, is_lerobot_policy_dir
from tests.commands.cli import run as run_cli
from tests.synthetic import make_dataset


def run(argv, capsys):
    code, out, err = run_cli(capsys, *argv)
    return code, " ".join(out.split()), " ".join(err.split())


@pytest.mark.parametrize("fields, message", [
    ({"policy": "pi0"}, "unknown peer policy 'pi0'; choose one of act, diffusion"),
    ({"model": "huge"}, "unknown model size 'huge'; choose one of small, lerobot"),
    ({"action": "delta"}, "unknown action 'delta'; choose one of auto, command, next"),
    ({"steps": 0}, "`steps` must be >= 1, got 0"),
    ({"image_size": 8}, "`image_size` must be within 32..512, got 8"),
    ({"n_action_steps": 21}, "`n_action_steps` must be within 1..20 for act (chunk_size), got 21"),
    ({"policy": "diffusion", "n_action_steps": 16},
     "`n_action_steps` must be within 1..15 for diffusion (horizon - n_obs_steps + 1), got 16"),
    ({"policy": "diffusion", "horizon": 10}, "`horizon` must be a multiple of 4 for diffusion"),
])
def test_bad_options_are_one_clear_error(fields, message):
    with pytest.raises(UsageError, match=re.escape(message)):
        PeerConfig(dataset="ds", out="out", **fields).validate()


def test_defaults_resolve_per_policy():
    act, dp = PeerConfig("ds", "o").validate(), PeerConfig("ds", "o", policy="diffusion").validate()
    assert (act.resolved_action_steps(), dp.resolved_action_steps()) == (5, 8)
    assert act.resolved_lr() == dp.resolved_lr() == 1e-4
    assert PeerConfig("ds", "o", lr=3e-5).resolved_lr() == 3e-5


def _folder(tmp_path, kind="act", step=None):
    (tmp_path / "config.json").write_text(json.dumps({"type": kind}))
    (tmp_path / "model.safetensors").write_bytes(b"")
    good = {"registry_name": "normalizer_processor", "config": {},
            "state_file": "policy_preprocessor_step_3_normalizer_processor.safetensors"}
    for name in ("policy_preprocessor.json", "policy_postprocessor.json"):
        (tmp_path / name).write_text(json.dumps({"steps": [step or good]}))
    return tmp_path


def test_a_well_formed_folder_passes_the_check(tmp_path):
    assert is_lerobot_policy_dir(_folder(tmp_path)) and check_folder(tmp_path)["type"] == "act"
    assert not is_lerobot_policy_dir(tmp_path / "missing")


def test_a_policy_type_holodex_does_not_run_is_refused(tmp_path):
    with pytest.raises(InputError, match="policy type 'pi0' is not one holodex runs"):
        check_folder(_folder(tmp_path, kind="pi0"))


@pytest.mark.parametrize("step, message", [
    ({"class": "subprocess.Popen", "config": {"args": ["touch", "x"]}}, "would run code from the folder"),
    ({"registry_name": "normalizer_processor", "class": "os.system"}, "would run code from the folder"),
    ({"registry_name": "normalizer_processor", "state_file": "../../elsewhere.safetensors"},
     "is not a safetensors file beside it"),
    ({"registry_name": "normalizer_processor", "state_file": "weights.pt"}, "is not a safetensors file"),
])
def test_a_processor_that_could_run_code_is_refused_before_lerobot_sees_it(tmp_path, step, message):
    with pytest.raises(InputError, match=message):
        check_folder(_folder(tmp_path, step=step))


def test_a_foreign_folder_without_holodex_metadata_is_one_clear_error(tmp_path):
    with pytest.raises(InputError, match="holodex cannot tell its cameras and joints"):
        holodex_meta(_folder(tmp_path))


def test_sim_eval_of_an_unsafe_folder_fails_with_the_file_named(tmp_path, capsys):
    (tmp_path / "pol").mkdir()
    folder = _folder(tmp_path / "pol", step={"class": "os.system"})
    code, out, err = run(["sim", "eval", folder, "--task", "rotate", "--episodes", "1"], capsys)
    assert code != 0 and "policy_preprocessor.json" in err and "would run code" in err


@pytest.mark.skipif(importlib.util.find_spec("lerobot") is not None, reason="lerobot is installed here")
def test_without_the_extra_train_policy_says_what_to_install(tmp_path, capsys):
    ds = make_dataset(tmp_path / "ds", episodes=2, frames=6)
    code, out, err = run(["train-policy", ds.path, "--policy", "act", "--out", tmp_path / "p"], capsys)
    assert code == 3 and 'pip install "holodex-vinn[lerobot]"' in err and not (tmp_path / "p").exists()
