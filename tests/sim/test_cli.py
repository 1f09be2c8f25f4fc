import json

import pytest

from holodex_cli.cli import main


def _run(capsys, *args):
    with pytest.raises(SystemExit) as e:
        main(list(args))
    out, err = capsys.readouterr()
    return e.value.code, out, err


def test_eval_json_prints_one_document(capsys):
    code, out, err = _run(capsys, "-q", "sim", "eval", "teacher", "--task", "touch",
                          "--episodes", "2", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["episodes"] == 2 and doc["task"] == "touch" and len(doc["outcomes"]) == 2
    assert 0.0 <= doc["ci95"][0] <= doc["success_rate"] <= doc["ci95"][1] <= 1.0


def test_record_json(capsys, tmp_path):
    code, out, _ = _run(capsys, "-q", "sim", "record", "--task", "touch", "--episodes", "1",
                        "--size", "16", "--cameras", "cam_1", "--no-depth",
                        "--out", str(tmp_path / "r"), "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["kind"] == "sim-recording" and doc["config"]["depth_cameras"] == []
    assert list(doc["episodes"][0]["messages"]) == [
        "/allegro_hand/commanded_joint_states", "/allegro_hand/joint_states",
        "/cam_1/color/image_raw/compressed"]


@pytest.mark.parametrize("args,code,message", [
    (["sim", "eval", "random", "--task", "nope"], 3, "unknown task 'nope'"),
    (["sim", "eval", "/no/such/bundle", "--task", "touch"], 2, "no such policy bundle"),
    (["sim", "record", "--task", "touch", "--episodes", "0", "--out", "x"], 3,
     "--episodes must be >= 1"),
])
def test_bad_input_is_one_line_and_an_exit_code(capsys, args, code, message):
    rc, out, err = _run(capsys, *args)
    assert rc == code and out == ""
    assert message in err and "Traceback" not in err
