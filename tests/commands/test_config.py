"""--config FILE on the pipeline commands: TOML/JSON option files, saved configs, flags win."""

import json
from pathlib import Path
from typing import List, Optional

import pytest
import typer

from holodex_cli.cli import app
from holodex_cli.commands._config import SAVED, configurable
from holodex_cli.errors import EXIT_INPUT, EXIT_USAGE
from tests.io.recordings import Cam, Spec, write_recording
from tests.commands.cli import run

try:
    from typer._click.core import ParameterSource
except ImportError:  # older typer on top of click
    from click.core import ParameterSource


@pytest.fixture
def recording(tmp_path):
    return write_recording(tmp_path / "ep_0.mcap", Spec(cams=[Cam()], duration=1.0))


def _demo_app(seen: dict) -> typer.Typer:
    demo = typer.Typer()

    @demo.command("go")
    @configurable()
    def go(
        ctx: typer.Context,
        source: Path = typer.Argument(...),
        out: Path = typer.Option(..., "--out"),
        image_size: int = typer.Option(64, "--image-size"),
        lr: Optional[float] = typer.Option(None, "--lr"),
        camera: Optional[List[str]] = typer.Option(None, "--camera"),
        channels_last: bool = typer.Option(True, "--channels-last/--no-channels-last"),
        as_json: bool = typer.Option(False, "--json"),
    ) -> None:
        seen.update(source=source, out=out, image_size=image_size, lr=lr, camera=camera,
                    channels_last=channels_last, as_json=as_json,
                    sources={n: ctx.get_parameter_source(n) for n in ("image_size", "lr", "out")})

    @demo.command("other")
    def other() -> None:  # a second command keeps "go" a subcommand
        pass

    return demo


def test_file_values_fill_only_what_the_command_line_left_at_its_default(tmp_path):
    seen: dict = {}
    cfg = tmp_path / "c.toml"
    cfg.write_text('image-size = 32\nlr = 1\ncamera = ["a", "b"]\nchannels_last = false\n'
                   'out = "from-file"\njson = true\n')
    with pytest.raises(SystemExit) as e:
        _demo_app(seen)(["go", "SRC", "--config", str(cfg), "--image-size", "96"])
    assert e.value.code == 0
    # the flag wins over the file; the rest (a required option among them) come from the file
    assert seen["image_size"] == 96 and seen["lr"] == 1.0 and isinstance(seen["lr"], float)
    assert seen["camera"] == ["a", "b"] and seen["channels_last"] is False and seen["as_json"] is True
    assert seen["out"] == Path("from-file") and seen["source"] == Path("SRC")
    assert seen["sources"] == {"image_size": ParameterSource.COMMANDLINE,
                               "lr": ParameterSource.DEFAULT_MAP, "out": ParameterSource.DEFAULT_MAP}
    seen.clear()
    with pytest.raises(SystemExit):
        _demo_app(seen)(["go", "SRC", "--out", "o"])  # no --config: the defaults
    assert seen["image_size"] == 64 and seen["sources"]["image_size"] == ParameterSource.DEFAULT


def test_ingest_reads_a_toml_file_and_its_flags_win(tmp_path, capsys, recording):
    cfg = tmp_path / "ingest.toml"
    cfg.write_text('size = 16\nskip = 1\nstate_sync = "nearest"\nhz = 10\n')
    code, out, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", cfg,
                         "--skip", "3", "--json")
    assert code == 0, err
    options = json.loads((tmp_path / "ds" / "manifest.json").read_text())["options"]
    assert (options["size"], options["skip"], options["state_sync"], options["hz"]) == (16, 3, "nearest", 10.0)


def test_a_json_file_of_option_names_works_too(tmp_path, capsys, recording):
    cfg = tmp_path / "ingest.json"
    cfg.write_text(json.dumps({"size": 16, "crop": ["0,0,24,24"], "no-depth": True}))
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", cfg)
    assert code == 0, err
    options = json.loads((tmp_path / "ds" / "manifest.json").read_text())["options"]
    assert options["crop"] == {"*": [0, 0, 24, 24]} and options["no_depth"] is True


@pytest.mark.parametrize("text,code,message", [
    ("sise = 16\n", EXIT_USAGE, "unknown key 'sise': holodex ingest has no --sise; did you mean 'size'?"),
    ('size = "big"\n', EXIT_USAGE, "key 'size': expected an integer, got \"big\" (a string)"),
    ("size = 1.5\n", EXIT_USAGE, "key 'size': expected an integer, got 1.5 (a number)"),
    ('salvage = "yes"\n', EXIT_USAGE, "key 'salvage': expected true or false"),
    ("crop = [1]\n", EXIT_USAGE, "key 'crop[0]': expected a string, got 1"),
    ("hz = true\n", EXIT_USAGE, "key 'hz': expected a number, got true"),
    ('sources = ["a.mcap"]\n', EXIT_USAGE, "key 'sources' is an argument of holodex ingest"),
    ("size = 16\nsize = 17\n", EXIT_INPUT, "--config: invalid TOML"),
    ("size = 16\n[nope\n", EXIT_INPUT, "--config: invalid TOML"),
    ("size = 16\nsize_ = 1\n", EXIT_USAGE, "unknown key 'size_'"),
])
def test_bad_config_files_are_one_line_naming_file_and_key(tmp_path, capsys, recording, text, code, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    rc, out, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", cfg)
    assert rc == code and out == "" and not (tmp_path / "ds").exists()
    assert err.startswith(f"error: {cfg}: ") and message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_unreadable_or_missing_config_files(tmp_path, capsys, recording):
    rc, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", tmp_path / "no.toml")
    assert rc == EXIT_INPUT and f"{tmp_path / 'no.toml'}: --config: no such file" in err
    (tmp_path / "empty_dir").mkdir()
    rc, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", tmp_path / "empty_dir")
    assert rc == EXIT_INPUT and "not a holodex artefact" in err
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00size")
    rc, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", tmp_path / "bin.toml")
    assert rc == EXIT_INPUT and "--config: unreadable" in err
    (tmp_path / "list.json").write_text("[1, 2]")
    rc, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", tmp_path / "list.json")
    assert rc == EXIT_INPUT and "expected a JSON object" in err


def test_a_saved_config_is_a_config_file_of_its_own_stage_only(tmp_path, capsys, recording):
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--size", "16",
                       "--skip", "1", "--min-motion", "0.001")
    assert code == 0, err
    for given in (tmp_path / "ds", tmp_path / "ds" / "manifest.json"):  # the directory or its manifest
        out = tmp_path / f"again_{given.name}"
        code, _, err = run(capsys, "ingest", recording, "--out", out, "--config", given, "--skip", "2")
        assert code == 0, err
        a = json.loads((tmp_path / "ds" / "manifest.json").read_text())["options"]
        b = json.loads((out / "manifest.json").read_text())["options"]
        assert b == {**a, "skip": 2}  # everything from the saved config but the flag given
    rc, _, err = run(capsys, "train-encoder", tmp_path / "ds", "--out", tmp_path / "enc",
                     "--config", tmp_path / "ds")
    assert rc == EXIT_USAGE and "a holodex dataset manifest; holodex train-encoder reads saved encoder configs" in err
    rc, _, err = run(capsys, "sim", "eval", "random", "--config", tmp_path / "ds")
    assert rc == EXIT_USAGE and "holodex sim eval keeps no saved config" in err


def test_a_dataset_saved_before_fit_existed_is_remade_squashed(tmp_path, capsys, recording):
    """A manifest of 0.5.0 or older has no options.fit: its config reads as --fit squash, what
    ingest then did, so --config and rerun remake the same frames."""
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--size", "16", "--fit", "squash")
    assert code == 0, err
    m = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    m["options"].pop("fit")
    (tmp_path / "old.json").write_text(json.dumps(m))
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "again", "--config", tmp_path / "old.json")
    assert code == 0, err
    assert json.loads((tmp_path / "again" / "manifest.json").read_text())["options"]["fit"] == "squash"


def test_a_saved_field_without_an_option_is_refused(tmp_path, capsys, recording):
    code, _, _ = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--size", "16")
    assert code == 0
    m = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    m["options"]["new_field"] = 1
    (tmp_path / "m.json").write_text(json.dumps(m))
    rc, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "x", "--config", tmp_path / "m.json")
    assert rc == EXIT_USAGE and "saved field options.new_field has no option of holodex ingest" in err
    m["options"].pop("new_field")
    m["options"]["video"]["auto"] = False  # a library-only setting the command line cannot give
    (tmp_path / "m.json").write_text(json.dumps(m))
    rc, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "x", "--config", tmp_path / "m.json")
    assert rc == EXIT_USAGE and "options.video.auto is False, which no option of holodex ingest sets" in err


def _commands(group, prefix=()):
    for name, cmd in group.commands.items():
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, prefix + (name,))
        else:
            yield prefix + (name,), cmd


def test_every_pipeline_command_has_config_and_every_table_names_real_options():
    group = typer.main.get_command(app)
    commands = dict(_commands(group))
    for name in [("ingest",), ("train-encoder",), ("build-index",), ("export",), ("export-dataset",),
                 ("act",), ("ablate",),
                 ("report",), ("quickstart",), ("sim", "record"), ("sim", "eval")]:
        assert any("--config" in p.opts for p in commands[name].params), name
    assert set(SAVED) == {"dataset", "encoder", "index", "policy", "sim-recording", "sweep", "report"}
    for kind, saved in SAVED.items():
        options = {o[2:] for p in commands[saved.command].params for o in p.opts if o.startswith("--")}
        targets = {e if isinstance(e, str) else e[0] for e in saved.fields.values()}
        assert targets <= options, (kind, targets - options)
        assert not set(saved.fields) & (set(saved.ignore) | set(saved.fixed)), kind


def test_fixed_settings_are_the_library_defaults():
    """A library default that changes must change the table too, or --config ARTEFACT refuses
    every artefact made with the new default."""
    import dataclasses

    from holodex_cli.knn.index_store import IndexConfig
    from holodex_cli.vinn_core.retrieval import VinnOptions

    defaults = {"index": {f.name: f.default for f in dataclasses.fields(IndexConfig)},
                "policy": {f"options.{f.name}": f.default for f in dataclasses.fields(VinnOptions)}}
    for kind, values in defaults.items():
        for field, value in SAVED[kind].fixed.items():
            assert values[field] == value, (kind, field)


def test_the_sweeps_vinn_rule_defaults_are_the_policys():
    """ablate scores the policy a user would export: the same rule by default."""
    from holodex_cli.ablation.config import SweepConfig
    from holodex_cli.vinn_core.retrieval import VinnOptions

    ablate = dict(_commands(typer.main.get_command(app)))[("ablate",)]
    flags = {p.name: p.default for p in ablate.params if p.param_type_name == "option"}
    for name in ("weighting", "buffer", "min_step", "temperature"):
        assert getattr(SweepConfig(), name) == getattr(VinnOptions(), name), name
        assert flags[name] is None, name  # not given: the sweep config's (VinnOptions') default


def _read_saved(tmp_path, path, manifest):
    """What --config MANIFEST gives each option of the command that made it (no run)."""
    import typing

    from holodex_cli.commands._config import read_config

    saved = SAVED[manifest["kind"]]
    command = dict(_commands(typer.main.get_command(app)))[saved.command]
    func = command.callback
    while hasattr(func, "__wrapped__"):
        func = func.__wrapped__
    (tmp_path / path).write_text(json.dumps(manifest))
    return read_config(tmp_path / path, command, typing.get_type_hints(func), saved,
                       " ".join(("holodex",) + saved.command))


def test_a_saved_sweep_config_reads_back_as_ablate_options(tmp_path):
    import dataclasses

    from holodex_cli.ablation.config import (SweepConfig, head_options, parse_algos, parse_demos,
                                             parse_ks, parse_policies)

    cfg = SweepConfig(algos=["byol", "vicreg"], policies=["vinn", "bc"], demos=[1, "all"], seeds=2,
                      k=[1, 5], cameras=["cam_1"], encoder_steps=None, encoder_epochs=2.0,
                      method_options=head_options(["byol", "vicreg"], 64), sim_task="spin",
                      sim_unseen=False, bc_use_state=True,
                      encoder_options={"augment": "vinn", "input_stage": "gray"})
    v = _read_saved(tmp_path, "sweep.json", {"kind": "sweep", "format_version": 1,
                                             "config": dataclasses.asdict(cfg)})
    assert (v["augment"], v["input_stage"]) == ("vinn", "gray")
    assert parse_algos(v["algos"]) == cfg.algos and parse_policies(v["policies"]) == cfg.policies
    assert parse_demos(v["demos"]) == cfg.demos and parse_ks(v["k"]) == cfg.k
    assert (v["head_dim"], v["epochs"], v["no_unseen"], v["bc_state"], v["camera"], v["sim_task"]) == \
        (64, 2, True, True, ["cam_1"], "spin")
    assert "steps" not in v  # None in the saved config: the option's default (--epochs wins)


def test_a_sweep_whose_encoder_options_no_option_sets_is_refused(tmp_path):
    import dataclasses

    from holodex_cli.ablation.config import SweepConfig
    from holodex_cli.errors import UsageError

    for options, given in (({}, None), ({"augment": "holodex"}, "holodex")):
        cfg = dataclasses.asdict(SweepConfig(encoder_options=options))
        v = _read_saved(tmp_path, "sweep.json", {"kind": "sweep", "format_version": 1, "config": cfg})
        assert v.get("augment") == given
    cfg = dataclasses.asdict(SweepConfig(encoder_options={"augment": "vinn", "lr": 0.1}))
    with pytest.raises(UsageError, match="saved field config.encoder_options.lr has no option of "
                                         "holodex ablate"):
        _read_saved(tmp_path, "sweep.json", {"kind": "sweep", "format_version": 1, "config": cfg})


def test_a_saved_encoder_config_reads_back_as_train_encoder_options(tmp_path):
    cfg = {"dataset": "ds", "out": "enc", "algo": "simclr", "cameras": ["cam_1"], "backbone": "small",
           "pretrained": None, "image_size": 32, "epochs": 2, "steps": 40, "batch_size": 8, "lr": 0.001,
           "optimizer": "sgd", "weight_decay": 0.0001, "lr_schedule": "constant", "warmup_steps": 2,
           "augment": "holodex", "device": "cpu", "precision": "fp32", "channels_last": False,
           "episodes": [0, 1, 3], "val_episodes": [], "val_every": 0, "val_k": 5, "val_k_max": 10,
           "val_weighting": "softmax", "val_temperature": 1.0, "val_mode": "current",
           "checkpoint_every": 50, "keep_checkpoints": False, "log_every": 10, "seed": 3,
           "resume": True, "overwrite": True, "num_threads": 2, "method_options": {"temperature": 0.2}}
    v = _read_saved(tmp_path, "enc.json", {"kind": "encoder", "format_version": 1, "config": cfg})
    assert v == {"algo": "simclr", "camera": ["cam_1"], "backbone": "small", "image_size": 32,
                 "epochs": 2, "batch_size": 8, "lr": 0.001, "optimizer": "sgd", "weight_decay": 0.0001,
                 "schedule": "constant", "augment": "holodex", "device": "cpu", "precision": "fp32",
                 "channels_last": False, "episodes": "0,1,3", "val_episodes": "none", "val_every": 0,
                 "checkpoint_every": 50, "keep_checkpoints": False, "seed": 3, "threads": 2,
                 "opt": ["temperature=0.2"]}  # steps: from the epochs; resume/overwrite: never


def test_an_index_saved_before_the_auto_probe_rule_reads_back_and_other_probe_counts_do_not(tmp_path):
    """Earlier releases saved ``ivf_nprobe`` 16, which build-index always used then: it reads as
    today's auto rule. A value no release's command used cannot be remade from the command line."""
    import dataclasses

    from holodex_cli.errors import UsageError
    from holodex_cli.knn.index_store import IndexConfig

    cfg = dataclasses.asdict(IndexConfig(cameras=["cam_1"], episodes=[0, 2], index_type="ivf", k_ahead=2))
    for nprobe in (None, 16):
        v = _read_saved(tmp_path, "idx.json", {"kind": "index", "format_version": 1,
                                               "config": {**cfg, "ivf_nprobe": nprobe}})
        assert v == {"camera": ["cam_1"], "episodes": "0,2", "index": "ivf", "k_ahead": 2,
                     "batch_size": 64, "device": "cpu"}
    with pytest.raises(UsageError, match=r"saved field config.ivf_nprobe is 8, which no option of "
                                         r"holodex build-index sets \(it always uses None\)"):
        _read_saved(tmp_path, "idx.json", {"kind": "index", "format_version": 1,
                                           "config": {**cfg, "ivf_nprobe": 8}})


def test_a_list_for_a_single_valued_option_is_named_as_such(tmp_path, capsys, recording):
    (tmp_path / "c.toml").write_text("size = [16]\n")
    rc, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--config", tmp_path / "c.toml")
    assert rc == EXIT_USAGE and "key 'size': expected an integer, got a list" in err


def test_a_sweep_rerun_keeps_its_shard_or_merge():
    rerun_options = SAVED["sweep"].rerun_options
    assert rerun_options({"provenance": {"command": "holodex ablate ds --out s --shard 1/4"}}) == ("--shard", "1/4")
    assert rerun_options({"provenance": {"command": "holodex ablate ds --shard=0/2 --out s"}}) == ("--shard", "0/2")
    assert rerun_options({"provenance": {"command": "holodex ablate ds --out s"}}) == ()
    assert rerun_options({"merged_from": ["a", "b"], "provenance": {}}) == ("--merge",)
