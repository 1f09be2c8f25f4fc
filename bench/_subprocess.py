"""Run a benchmark step in a fresh Python process and measure it (shared by the bench scripts)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]


class Measured(NamedTuple):
    wall_s: float
    peak_rss_mb: float
    cpu_s: float  # user + system: steadier than wall time on a shared machine
    stdout: str


def run_python(code: str, *args: str, root: Path | None = None) -> Measured:
    """Wall seconds, peak RSS, CPU seconds and stdout of ``python -c code args`` (importing
    holodex from ``root``, this checkout by default)."""
    env = {**os.environ, "PYTHONPATH": str(root or ROOT)}
    t = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, env=env, cwd=root or ROOT)
    out = p.stdout.read().decode()
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"benchmark subprocess failed ({status})")
    return Measured(wall, usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime, out.strip())
