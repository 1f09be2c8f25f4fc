"""Shared sim fixtures: small recordings made once per test session."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")


@pytest.fixture(scope="session")
def touch_recording(tmp_path_factory):
    """Two touch episodes, 3 cameras at 32x32 plus cam_1 depth; returns (dir, manifest)."""
    from holodex_cli.sim.recorder import RecordConfig, record

    out = tmp_path_factory.mktemp("rec") / "touch"
    manifest = record(RecordConfig(task="touch", episodes=2, seed=11, image_size=32), out)
    return out, manifest
