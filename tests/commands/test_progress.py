"""Progress that is right: the rate in readable units, an ETA for units of unequal cost, the
sweep's stage lines (issue 29)."""

import pytest

from holodex_cli.progress import KindClock, rate_text, remaining_seconds


@pytest.mark.parametrize("per_second, unit, text", [
    (2.5, "step", "2.5 step/s"),
    (1.0, "img", "1.0 img/s"),
    (0.5, "cell", "2.0 s/cell"),
    (1 / 41.2, "cell", "41 s/cell"),  # the sweep's cells: never "0.0 cell/s"
    (0.0, "cell", ""),
    (None, "cell", ""),
])
def test_rate_text(per_second, unit, text):
    assert rate_text(per_second, unit) == text


def test_remaining_seconds_weights_each_kind_by_its_own_mean():
    finished = {"encoder setup": [300.0], "vinn": [10.0, 14.0]}
    # 1 more encoder (300 s), 3 VINN cells (12 s each), 2 BC cells: none done, so the mean cell (12 s)
    assert remaining_seconds(finished, {"encoder setup": 1, "vinn": 3, "bc": 2},
                             setup_kinds=["encoder setup"]) == pytest.approx(300 + 36 + 24)


def test_remaining_seconds_unknown_until_a_setup_and_a_cell_are_timed():
    setup = ["encoder setup"]
    assert remaining_seconds({}, {"vinn": 2}, setup) is None
    assert remaining_seconds({"encoder setup": [300.0]}, {"vinn": 2}, setup) is None  # no cell yet
    assert remaining_seconds({"vinn": [5.0]}, {"encoder setup": 1, "vinn": 2}, setup) is None
    assert remaining_seconds({"vinn": [5.0]}, {"vinn": 0}, setup) == 0.0
    # a setup of another kind (the random encoder's embedding pass) from the setups timed so far
    assert remaining_seconds({"encoder setup": [30.0], "vinn": [5.0]},
                             {"random setup": 1, "vinn": 2},
                             ["encoder setup", "random setup"]) == pytest.approx(30 + 10)


def test_the_first_cell_does_not_carry_its_encoder_into_the_eta():
    """The naive ETA (elapsed / cells done x cells left) after a first cell that waited for a
    300 s encoder training is 10x too high; the clock times the setup apart."""
    now = [0.0]
    clock = KindClock({"encoder setup": 1, "vinn": 11}, ["encoder setup"], clock=lambda: now[0])
    now[0] = 300.0
    clock.lap("encoder setup")
    now[0] = 303.0
    assert clock.lap("vinn") == pytest.approx(3.0)
    assert clock.eta() == pytest.approx(10 * 3.0)  # naive: 303 s per cell x 10 = 3030 s
    clock.skip("vinn")  # found done on disk: not timed, one fewer to go
    assert clock.remaining["vinn"] == 9 and clock.eta() == pytest.approx(9 * 3.0)


def test_plain_progress_lines_use_the_given_eta_and_seconds_per_unit(capsys, monkeypatch):
    from holodex_cli.commands import _ui

    monkeypatch.setattr(_ui, "PLAIN_EVERY_S", 0.0)
    monkeypatch.setitem(_ui._state, "verbosity", 0)  # whatever a test before left
    monkeypatch.setattr(_ui.err_console, "_force_terminal", False)  # plain lines, not a bar
    times = iter([0.0, 80.0, 80.0, 80.0, 80.0])
    monkeypatch.setattr(_ui.time, "monotonic", lambda: next(times))
    with _ui.rich_progress("ablate", total=4, unit="cell") as task:
        task.set_eta(90.0)
        task.advance(2)
    line = capsys.readouterr().err.splitlines()[0]
    assert line.startswith("ablate: 2/4 (50%), 40 s/cell, 80 s elapsed, eta 90 s"), line
