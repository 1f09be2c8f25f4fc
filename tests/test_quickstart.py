import json
from pathlib import Path

import numpy as np
import pytest

from holodex_cli.errors import InputError, OutputExistsError
from holodex_cli.quickstart import QuickstartConfig, find_data_samples, run_quickstart
from tests.io.recordings import Cam, Spec, write_recording


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("recordings")
    for i in range(4):
        write_recording(d / f"take_{i}.mcap", Spec(cams=[Cam(rate=10.0)], duration=3.0))
    return d


def tiny(recordings, **changes):
    base = dict(data=str(recordings), image_size=32, encoder_steps=3, encoder_batch_size=8,
                bc_steps=3, demos=[1, "all"], k=[1, 3], sim_episodes=0, head_dim=64)
    base.update(changes)
    return QuickstartConfig(**base)


def test_quickstart_runs_the_whole_pipeline(recordings, tmp_path):
    out = tmp_path / "qs"
    s = run_quickstart(out, tiny(recordings))
    for key in ("dataset", "encoder", "index", "policy", "sweep"):
        assert Path(s[key]).is_dir() and Path(s[key]).resolve().is_relative_to(out.resolve())
    assert (out / "report" / "report.html").is_file() and s["report"].endswith("report.html")
    assert json.loads((out / "policy" / "manifest.json").read_text())["policy"]["type"] == "vinn"
    h = s["headline"]
    assert h["demos"] == 3 and {"vinn", "bc_rep", "random_init", "mean_action"} <= set(h)
    assert all(np.isfinite(h[k]["mse"]) for k in ("vinn", "bc_rep", "random_init", "mean_action"))
    # the held-out episode reached neither the encoder nor the index
    held = set(s["episodes"]["held_out"])
    enc = json.loads((out / "sweep" / "encoders" / "byol-s0" / "manifest.json").read_text())
    idx = json.loads((out / "index" / "manifest.json").read_text())
    assert held and not held & set(enc["config"]["episodes"]) and not held & set(idx["config"]["episodes"])
    assert enc["config"]["augment"] == "vinn"  # the quickstart's crop (bundled demos: spin)
    assert s["policy_check"]["nearest"]["episode"] not in held
    assert s["counters"]["encoder_trainings"] == 1
    assert "no sim task" in s["sim"]["note"]
    assert set(s["timings_s"]) == {"ingest", "train_and_evaluate", "index_and_export", "report"}


def test_quickstart_refuses_an_existing_output(recordings, tmp_path):
    (tmp_path / "qs").mkdir()
    with pytest.raises(OutputExistsError, match="`overwrite`"):
        run_quickstart(tmp_path / "qs", tiny(recordings))


def test_missing_data_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="no such recordings directory"):
        find_data_samples(tmp_path / "nope")


def test_bad_settings_fail_before_anything_is_written(recordings, tmp_path):
    from holodex_cli.errors import UsageError

    with pytest.raises(UsageError, match="`sim_episodes` must be >= 0, got -1"):
        run_quickstart(tmp_path / "qs", QuickstartConfig(data=str(recordings), sim_episodes=-1))
    with pytest.raises(UsageError, match="unknown algorithm"):
        QuickstartConfig(algo="dino").validate()
    with pytest.raises(UsageError, match="unknown augmentation preset 'zoom'; choose one of holodex, vinn"):
        run_quickstart(tmp_path / "qs", QuickstartConfig(data=str(recordings), augment="zoom"))
    assert not (tmp_path / "qs").exists()
    assert QuickstartConfig().validate().algo == "byol"
