"""``holodex sim eval replay|state-nn --demos DATASET``: results and one-line errors."""

import json

import numpy as np
import pytest

from holodex_cli.cli import main
from tests.sim.test_references_demos import _axis, _write


def _run(capsys, *args):
    with pytest.raises(SystemExit) as e:
        main(list(args))
    out, err = capsys.readouterr()
    return e.value.code, out, err


@pytest.fixture
def demos(tmp_path):
    rest = np.array([0.0, 0.12, 0.12, 0.08] * 3 + [0.45, 0.15, 0.15, 0.1], np.float32)
    return _write(tmp_path / "demos", [rest + _axis(1, np.linspace(0, 0.6, 6)), rest + _axis(5, [0, 0.3])])


@pytest.mark.parametrize("name", ["replay", "state-nn"])
def test_eval_json_reports_a_reference_like_a_policy(capsys, demos, name):
    code, out, _ = _run(capsys, "-q", "sim", "eval", name, "--task", "touch", "--episodes", "2",
                        "--demos", str(demos), "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["policy"] == f"{name}:{demos}"  # names the reference and its demos
    assert doc["episodes"] == 2 and len(doc["outcomes"]) == 2 and doc["rate_hz"] == 5.0
    teacher = json.loads(_run(capsys, "-q", "sim", "eval", "teacher", "--task", "touch",
                              "--episodes", "1", "--json")[1])
    assert set(doc) == set(teacher) and teacher["policy"] == "teacher"  # the same form


@pytest.mark.parametrize("args,code,message", [
    (["replay"], 3, "the replay reference needs the training demos: pass --demos DATASET"),
    (["state-nn"], 3, "the state-nn reference needs the training demos"),
    (["oracle"], 2, "oracle: no such policy bundle (or use a reference: teacher, random, replay, "
                    "state-nn, pose-nn)"),
    (["random", "--demos", "DEMOS"], 3, "the random reference takes no demos"),
    (["replay", "--demos", "MISSING"], 2, "no such dataset; give --demos a dataset that holodex ingest wrote"),
    (["state-nn", "--demos", "OTHER"], 2, "the dataset's 16 joints do not match the sim's Allegro hand"),
])
def test_eval_reference_errors_are_one_line(capsys, tmp_path, demos, args, code, message):
    other = _write(tmp_path / "other", [np.zeros((2, 16))], joint_names=[f"j{i}" for i in range(16)])
    paths = {"DEMOS": str(demos), "MISSING": str(tmp_path / "missing"), "OTHER": str(other)}
    args = [paths.get(a, a) for a in args]
    got, out, err = _run(capsys, "sim", "eval", *args, "--task", "touch", "--episodes", "1")
    assert got == code and out == ""
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    if "OTHER" in paths and args[-1] == str(other):
        assert str(other) in err  # names the file
