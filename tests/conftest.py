import os
from pathlib import Path

import pytest

# Keep torch/FAISS/OpenMP from oversubscribing the 2 CI cores.
os.environ.setdefault("OMP_NUM_THREADS", "2")
os.environ.setdefault("MUJOCO_GL", "egl")

THIRD_PARTY = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "third_party"


@pytest.fixture
def third_party() -> Path:
    """The real ROS recordings in ../shared/fixtures/third_party (skip when absent)."""
    if not THIRD_PARTY.is_dir():
        pytest.skip(f"third-party fixtures not found at {THIRD_PARTY}")
    return THIRD_PARTY
