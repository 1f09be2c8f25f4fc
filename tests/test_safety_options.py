"""Ingest options have bounds and impossible clocks are clear errors, not tracebacks (issue 11)."""

from __future__ import annotations

import numpy as np
import pytest

from holodex_cli.cli import main
from holodex_cli.errors import EXIT_INPUT, EXIT_USAGE, InputError
from holodex_cli.io.ingest_options import MAX_TICKS, check_span
from tests.io.recordings import Spec, write_recording


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main(["-q"] + [str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


@pytest.fixture
def recording(tmp_path):
    return write_recording(tmp_path / "a.mcap", Spec(duration=1.0))


@pytest.mark.parametrize("option, value, message", [
    ("--hz", "inf", "--hz must be > 0 and at most 1000 Hz, got inf"),
    ("--hz", "nan", "--hz must be > 0 and at most 1000 Hz, got nan"),
    ("--hz", "1e10", "--hz must be > 0 and at most 1000 Hz"),
    ("--hz", "1e9", "--hz must be > 0 and at most 1000 Hz"),
    ("--hz", "0", "--hz must be > 0"),
    ("--hz", "-5", "--hz must be > 0"),
    ("--tolerance", "inf", "--tolerance must be > 0 seconds and at most 3600, got inf"),
    ("--tolerance", "nan", "--tolerance must be > 0 seconds"),
    ("--tolerance", "0", "--tolerance must be > 0 seconds"),
    ("--size", "100000", "--size must be > 0 and at most 4096, got 100000"),
    ("--size", "0", "--size must be > 0"),
    ("--min-motion", "nan", "--min-motion must be >= 0 (and finite), got nan"),
    ("--min-motion", "-1", "--min-motion must be >= 0"),
])
def test_out_of_range_options_exit_3_with_one_line(tmp_path, capsys, recording, option, value, message):
    code, out, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", option, value)
    assert code == EXIT_USAGE, err
    assert err.strip().splitlines() == [f"error: {message}" + err.strip().split(message, 1)[1]]
    assert "Traceback" not in err and not (tmp_path / "ds").exists()


def test_high_but_sane_rates_still_work(tmp_path, capsys, recording):
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--hz", "50",
                       "--tolerance", "3600")
    assert code == 0, err


def test_an_implausible_span_is_an_input_error():
    check_span([np.array([0, 10**9]), np.array([0, 2 * 10**9])], 5.0, "x.mcap")  # fine
    far = 10**18  # 31 years of nanoseconds
    with pytest.raises(InputError, match=r"x\.mcap: the streams overlap for 1e\+09 s, .* ticks at 5 Hz "
                                         rf"\(more than {MAX_TICKS}\); .*corrupt clock"):
        check_span([np.array([0, far]), np.array([0, far])], 5.0, "x.mcap")


def test_a_time_beyond_int64_exits_2(tmp_path, capsys, recording, monkeypatch):
    import holodex_cli.io.ingest_episode as ingest_mod  # (pass 1 scans)

    def overflow(*a, **k):
        raise OverflowError("Python int too large to convert to C long")

    monkeypatch.setattr(ingest_mod, "scan", overflow)
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds")
    assert code == EXIT_INPUT and "does not fit in int64 nanoseconds" in err and "a.mcap" in err
    assert not (tmp_path / "ds").exists()
