"""Bad LeRobot input: one clear line naming the file and a non-zero exit. These need no lerobot
(meta/info.json is checked as plain JSON before lerobot is imported), so they run everywhere."""

from __future__ import annotations

import importlib.util
import json

import pytest

from holodex_cli.cli import main
from tests.synthetic import make_dataset

INFO = {"codebase_version": "v3.0", "fps": 5, "total_episodes": 1, "total_frames": 2,
        "features": {"observation.images.cam_1": {"dtype": "image", "shape": [8, 8, 3],
                                                  "names": ["height", "width", "channels"]},
                     "observation.state": {"dtype": "float32", "shape": [2], "names": ["a", "b"]},
                     "timestamp": {"dtype": "float32", "shape": [1], "names": None}}}


def run(argv, capsys):
    try:
        main(["-q", *map(str, argv)])
        code = 0
    except SystemExit as e:
        code = e.code or 0
    out = capsys.readouterr()
    return code, out.out, out.err


def lerobot_dir(tmp_path, info=INFO, raw=None):
    root = tmp_path / "lr"
    (root / "meta").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(raw if raw is not None else json.dumps(info))
    return root


def one_line_error(code, err, *needles):
    assert code != 0
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    text = " ".join(" ".join(lines).split())  # rich may wrap the one line on narrow terminals
    assert text.startswith("error:"), err
    for n in needles:
        assert n in text, text
    return text


def test_not_a_lerobot_dataset(tmp_path, capsys):
    root = lerobot_dir(tmp_path, raw="{not json")
    code, _, err = run(["ingest", root, "--out", tmp_path / "out"], capsys)
    one_line_error(code, err, "meta/info.json", "not a LeRobot dataset")
    assert code == 2 and not (tmp_path / "out").exists()
    (root / "meta" / "info.json").unlink()
    code, _, err = run(["ingest", root, "--out", tmp_path / "out"], capsys)
    one_line_error(code, err, str(root), "meta/info.json is missing")
    (root / "meta" / "info.json").write_text(json.dumps({"features": {}}))
    code, _, err = run(["ingest", root, "--out", tmp_path / "out"], capsys)
    one_line_error(code, err, "meta/info.json", "no codebase_version")


def test_unsupported_format_version(tmp_path, capsys):
    root = lerobot_dir(tmp_path, {**INFO, "codebase_version": "v2.1"})
    code, _, err = run(["ingest", root, "--out", tmp_path / "out"], capsys)
    one_line_error(code, err, "meta/info.json", "v2.1 is not supported")
    assert code == 2


def test_feature_neither_image_nor_vector(tmp_path, capsys):
    info = json.loads(json.dumps(INFO))
    info["features"]["observation.pointcloud"] = {"dtype": "float32", "shape": [100, 3], "names": None}
    root = lerobot_dir(tmp_path, info)
    code, _, err = run(["ingest", root, "--out", tmp_path / "out"], capsys)
    one_line_error(code, err, "meta/info.json", "'observation.pointcloud'", "neither an image")
    info["features"]["observation.pointcloud"] = {"dtype": "string", "shape": [1], "names": None}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    code, _, err = run(["ingest", root, "--out", tmp_path / "out"], capsys)
    one_line_error(code, err, "meta/info.json", "'observation.pointcloud'")


def test_export_options_are_checked(tmp_path, capsys):
    ds = make_dataset(tmp_path / "ds", episodes=1, frames=4)
    code, _, err = run(["export-dataset", ds.path, "--format", "rlds", "--out", tmp_path / "o"], capsys)
    one_line_error(code, err, "--format must be one of lerobot")
    code, _, err = run(["export-dataset", ds.path, "--format", "lerobot", "--action", "jerk",
                        "--out", tmp_path / "o"], capsys)
    one_line_error(code, err, "--action must be one of auto, next, command, delta, both")
    code, _, err = run(["export-dataset", tmp_path / "nope", "--format", "lerobot", "--out", tmp_path / "o"], capsys)
    assert code == 2
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(importlib.util.find_spec("lerobot") is not None, reason="lerobot is installed")
def test_without_lerobot_the_error_names_the_extra(tmp_path, capsys):
    ds = make_dataset(tmp_path / "ds", episodes=1, frames=4)
    code, _, err = run(["export-dataset", ds.path, "--format", "lerobot", "--out", tmp_path / "o"], capsys)
    one_line_error(code, err, "holodex-vinn[lerobot]")
    assert code == 3 and not (tmp_path / "o").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".o.")]
    root = lerobot_dir(tmp_path)
    code, _, err = run(["ingest", root, "--out", tmp_path / "back"], capsys)
    one_line_error(code, err, "holodex-vinn[lerobot]")
    assert code == 3 and not (tmp_path / "back").exists()


def test_command_actions_need_a_dataset_with_commands(tmp_path, capsys):
    ds = make_dataset(tmp_path / "ds", episodes=1, frames=4)
    code, _, err = run(["export-dataset", ds.path, "--format", "lerobot", "--action", "command",
                        "--out", tmp_path / "lr"], capsys)
    one_line_error(code, err, str(ds.path), "--action command needs commanded targets")
    assert code == 3 and not (tmp_path / "lr").exists()
