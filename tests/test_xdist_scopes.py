"""The test scheduler's units: a module stays on one worker; the bounds file splits per task."""

import pytest

from tests.conftest import xdist_scope

BOUNDS = "tests/sim/test_references_bounds.py"


@pytest.mark.parametrize("nodeid, scope", [
    ("tests/io/test_scan.py::test_a", "tests/io/test_scan.py"),
    ("tests/io/test_scan.py::test_a[h264-0]", "tests/io/test_scan.py"),
    ("tests/io/test_scan.py::test_a[spin/replay]", "tests/io/test_scan.py"),  # not a split file
    (f"{BOUNDS}::test_reference_bounds[spin/replay]", f"{BOUNDS}::spin"),
    (f"{BOUNDS}::test_reference_bounds[can-spin/state-nn]", f"{BOUNDS}::can-spin"),
    (f"{BOUNDS}::test_the_early_verdict_is_the_full_runs", BOUNDS),  # no task: the module's
])
def test_each_test_goes_to_its_modules_worker_and_the_bounds_split_per_task(nodeid, scope):
    assert xdist_scope(nodeid) == scope


def test_the_split_files_exist():
    """A renamed bounds file would silently run as one unit again, setting the run's length."""
    from pathlib import Path

    from tests.conftest import SPLIT_BY_FIRST_PARAM

    root = Path(__file__).resolve().parents[1]
    assert SPLIT_BY_FIRST_PARAM and all((root / m).is_file() for m in SPLIT_BY_FIRST_PARAM)
