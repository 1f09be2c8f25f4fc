import dataclasses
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


def test_quickstart_refuses_an_existing_output_that_is_no_quickstart(recordings, tmp_path):
    (tmp_path / "qs").mkdir()
    (tmp_path / "qs" / "notes.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match=r"qs: already exists and holds no quickstart to "
                                                r"continue \(no quickstart.json\); pass `overwrite`"):
        run_quickstart(tmp_path / "qs", tiny(recordings))
    assert [p.name for p in (tmp_path / "qs").iterdir()] == ["notes.txt"]


def _interrupt_at(monkeypatch, module: str, name: str) -> None:
    import importlib

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(importlib.import_module(module), name, interrupted)


def _never(monkeypatch, module: str, name: str) -> None:
    import importlib

    def must_not_run(*args, **kwargs):
        raise AssertionError(f"{name} ran again on a resumed quickstart")

    monkeypatch.setattr(importlib.import_module(module), name, must_not_run)


def test_an_interrupted_quickstart_continues_where_it_stopped(recordings, tmp_path, monkeypatch):
    """Issue 29: an interrupt kept the dataset and the sweep, and a rerun was refused (exit 4).
    Now the finished stages are kept and said; a rerun with the same settings does only the rest."""
    from holodex_cli.quickstart import finished_stages, saved_config

    out = tmp_path / "qs"
    cfg = tiny(recordings)
    with monkeypatch.context() as m:
        _interrupt_at(m, "holodex_cli.knn.build", "build_index")  # after the sweep
        with pytest.raises(KeyboardInterrupt):
            run_quickstart(out, cfg)
    stages = finished_stages(out)
    cells = len(list((out / "sweep" / "cells").glob("*.json")))
    assert cells > 0
    assert stages == {"done": ["the dataset", "the encoder", f"{cells} sweep cells"],
                      "left": ["the index", "the policy bundle", "the report"], "cells": cells}
    assert saved_config(out) == dataclasses.replace(cfg, data=str(recordings.resolve()))

    with monkeypatch.context() as m:  # the finished stages are not done again
        _never(m, "holodex_cli.io.ingest", "ingest")
        _never(m, "holodex_cli.ablation.adapters", "train_encoder")
        s = run_quickstart(out, cfg)
    assert s["resumed"] == ["the dataset", "the encoder", f"{cells} sweep cells"]
    assert s["skipped"] == ["dataset"] and s["counters"]["encoder_trainings"] == 0
    assert s["counters"].get("cells_computed", 0) == 0
    assert (out / "report" / "report.html").is_file() and finished_stages(out)["left"] == []

    with monkeypatch.context() as m:  # a finished one: every stage kept, the summary again
        for module, name in (("holodex_cli.io.ingest", "ingest"),
                             ("holodex_cli.ablation.adapters", "train_encoder"),
                             ("holodex_cli.knn.build", "build_index"),
                             ("holodex_cli.knn.export", "export_policy"),
                             ("holodex_cli.reporting.report", "build_report")):
            _never(m, module, name)
        again = run_quickstart(out, cfg)
    assert again["skipped"] == ["dataset", "index", "policy", "report"]
    assert again["headline"] == s["headline"]


def test_other_settings_are_refused_with_one_line(recordings, tmp_path, monkeypatch):
    from holodex_cli.errors import UsageError
    from holodex_cli.quickstart import saved_config

    out = tmp_path / "qs"
    with monkeypatch.context() as m:
        _interrupt_at(m, "holodex_cli.ablation", "run_sweep")
        with pytest.raises(KeyboardInterrupt):
            run_quickstart(out, tiny(recordings))
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    with pytest.raises(UsageError, match=r"qs: this quickstart was started with other settings "
                                         r"\(`encoder_steps` 3 -> 5, `seed` 0 -> 1\); give the same "
                                         r"ones to continue it \(`resume` takes the saved ones\), "
                                         r"`overwrite` to start again, or choose another `out`$"):
        run_quickstart(out, tiny(recordings, encoder_steps=5, seed=1))
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before  # nothing touched
    with monkeypatch.context() as m:  # `overwrite` starts again, with the new settings
        _interrupt_at(m, "holodex_cli.ablation", "run_sweep")
        with pytest.raises(KeyboardInterrupt):
            run_quickstart(out, tiny(recordings, encoder_steps=5), overwrite=True)
    assert saved_config(out).encoder_steps == 5


def test_an_interrupt_before_the_dataset_was_written_leaves_no_output(recordings, tmp_path,
                                                                     monkeypatch):
    _interrupt_at(monkeypatch, "holodex_cli.io.ingest", "ingest")
    with pytest.raises(KeyboardInterrupt):
        run_quickstart(tmp_path / "qs", tiny(recordings))
    assert list(tmp_path.iterdir()) == []  # no OUT, no lock beside it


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


def test_the_printed_summary_opens_with_the_verdict_and_gives_vinns_chance_levels(
        recordings, tmp_path, capsys, monkeypatch):
    import holodex_cli.quickstart as qs
    from tests.commands.cli import run

    s = run_quickstart(tmp_path / "qs", tiny(recordings))
    one = s["headline"]["vinn"]["one_second"]
    assert one["random_pick"] > one["mean_action"]  # a single frame's chance level is above it
    monkeypatch.setattr(qs, "run_quickstart", lambda *a, **k: s)  # the CLI prints this summary
    code, out, err = run(capsys, "quickstart", "--data", recordings, "--out", tmp_path / "cli")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[1] == s["verdict"] and lines[1].startswith("Verdict: no closed-loop scores")
    said = " ".join(out.split())
    assert (f"over 1 s its nearest frame's error is {one['nearest']:.2f} against a random frame's "
            f"{one['random_pick']:.2f} and the mean action's {one['mean_action']:.2f}") in said
    assert f"(try: holodex act {s['policy']} {s['dataset']})" in said
