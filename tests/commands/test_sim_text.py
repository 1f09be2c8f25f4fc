"""`sim eval`'s text output in words, not Python dict reprs (issue 29)."""

import pytest

from holodex_cli.commands.sim import failure_words, pose_words


def test_pose_errors_in_words():
    assert pose_words({"position_mm": 12.3, "angle_deg": 4.0, "goal_deg": 30.5, "cost": 46.8}) == \
        "position 12.3 mm, angle 4°, turn still to go 30.5°"
    assert pose_words({"position_mm": 3.25, "yaw_deg": 9.0, "cost": 12.25}) == "position 3.25 mm, yaw 9°"
    assert pose_words({"tilt_rad": 0.5, "grip": 2.0}) == "tilt 0.5 rad, grip 2"
    assert pose_words({"cost": 1.0}) == "-"


def test_failures_in_words():
    assert failure_words({"timed out": 3, "wrong way": 2}) == "failures: timed out 3, wrong way 2"
    assert failure_words({"turned_past": 1}) == "failures: turned past 1"


def test_sim_eval_prints_words(capsys):
    from holodex_cli.ablation.adapters import sim_unavailable_reason
    from tests.commands.cli import run

    if sim_unavailable_reason():
        pytest.skip(sim_unavailable_reason())
    code, out, err = run(capsys, "sim", "eval", "random", "--task", "spin", "-n", "1", "--seed", "7")
    assert code == 0, err
    assert out.startswith("random on spin (") and "{" not in out and "'" not in out
    assert "failures: " not in out or out.split("failures: ")[1].split()[-1].isdigit()
