import os
from pathlib import Path

import pytest

# Keep torch/FAISS/OpenMP from oversubscribing the 2 CI cores: one thread per pytest-xdist
# worker (`-n 2` in pyproject's addopts), both cores for a serial run (`-n 0`).
os.environ.setdefault("OMP_NUM_THREADS", "1" if os.environ.get("PYTEST_XDIST_WORKER") else "2")
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # xdist's workers get COLUMNS=80; the CLI's plain (non-terminal) width must not depend on it
    os.environ.pop("COLUMNS", None)
    os.environ.pop("LINES", None)

# Test modules whose parametrised cases (ids "FIRST/REST") split by FIRST onto different workers
# (their module fixtures cache per FIRST, so nothing is computed twice on one worker).
SPLIT_BY_FIRST_PARAM = ("tests/sim/test_references_bounds.py",)


def xdist_scope(nodeid: str) -> str:
    """The unit one worker runs: the test's module, or module::FIRST in SPLIT_BY_FIRST_PARAM."""
    module, _, rest = nodeid.partition("::")
    if module in SPLIT_BY_FIRST_PARAM and "[" in rest and "/" in rest:
        return f"{module}::{rest.split('[', 1)[1].split('/', 1)[0]}"
    return module


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """Every test module on one worker (they share module-scoped fixtures), except the reference
    bounds, one scope per task: the slowest file, which would otherwise set the run's length."""
    from xdist.scheduler import LoadScopeScheduling

    class ModuleScopes(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            return xdist_scope(nodeid)

    return ModuleScopes(config, log)


THIRD_PARTY = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "third_party"


@pytest.fixture
def third_party() -> Path:
    """The real ROS recordings in ../shared/fixtures/third_party (skip when absent)."""
    if not THIRD_PARTY.is_dir():
        pytest.skip(f"third-party fixtures not found at {THIRD_PARTY}")
    return THIRD_PARTY
