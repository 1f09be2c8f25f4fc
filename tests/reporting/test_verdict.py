import pytest

from holodex_cli.reporting.verdict import difference_interval, verdict
from tests.reporting.test_tables import cell, sim


def test_difference_interval_known_value():
    # Newcombe (1998), method 10, his example: 56/70 against 48/80 -> 0.0524 to 0.3339
    lo, hi = difference_interval(56, 70, 48, 80)
    assert (lo, hi) == pytest.approx((0.0524, 0.3339), abs=5e-4)


def test_no_clear_winner_when_the_difference_interval_includes_zero():
    cells = [cell(0, "vinn", "byol", 5, 0.3, sim=sim(6, 5)), cell(0, "bc", "scratch", 5, 0.9, sim=sim(5, 4))]
    line = verdict(cells)
    assert line.startswith("Verdict: no clear winner with 5 demos") and "includes no difference" in line


def test_the_random_init_reference_never_wins():
    cells = [cell(0, "vinn", "random", 5, 0.3, sim=sim(10, 10)), cell(0, "vinn", "byol", 5, 0.4, sim=sim(2, 1))]
    assert verdict(cells).startswith("Verdict: only VINN (BYOL) with 2/10")


def test_without_the_sim_it_names_the_offline_figure_that_tracks_success():
    cells = [cell(0, "vinn", "byol", 5, 0.3), cell(0, "vinn", "random", 5, 0.3)]
    cells[0]["one_second"] = {"nearest": 0.5, "random_pick": 1.0, "mean_action": 0.7}
    cells[1]["one_second"] = {"nearest": 0.8, "random_pick": 1.0, "mean_action": 0.7}
    line = verdict(cells)
    assert line.startswith("Verdict: no closed-loop scores")
    assert "VINN (BYOL) has the lowest 1 s action error" in line and "0.50" in line and "50% less" in line
