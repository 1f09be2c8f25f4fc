"""`ablate --executor submitit|ray --jobs N` with real jobs on a tiny sweep (issue 31): the same
cells as one process, a SIGKILLed job retried, a job that keeps failing, resuming across
executors, rerun, and Ctrl-C.

Which figures are deterministic: every cell's field but ``eval_s`` (its evaluation time, a
timing) is equal exactly, given the same torch/FAISS threads per process. BC-Rep heads' ``mse``
and ``train_loss`` change in their last digits with another thread count (the order of torch's
parallel float reductions), so the single-process reference runs at the jobs' one thread
(2 cores / 3 jobs).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from unittest import mock

import pytest

from holodex_cli.ablation.executors.job import TEST_SIGKILL_ENV, pinned_threads
from holodex_cli.cli import main

pytest.importorskip("submitit")
pytest.importorskip("ray")
pytestmark = pytest.mark.slow

# 2 seeds x (byol encoder group + reference group) = 4 groups, 16 cells
TINY = ["--algos", "byol", "--policies", "vinn,bc-rep", "--demos", "1,all", "--seeds", "2",
        "--k", "1", "--backbone", "small", "--image-size", "32", "--steps", "8",
        "--batch-size", "8", "--head-dim", "16", "--bc-steps", "8", "--sim-episodes", "0"]
SUBMITIT = ["--executor", "submitit", "--submitit-cluster", "local"]
NOT_DETERMINISTIC = {"eval_s"}  # a timing


def cli(*argv, env: dict | None = None) -> tuple[int, str, str]:
    """The CLI in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with mock.patch.dict(os.environ, env or {}), contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err), pytest.raises(SystemExit) as e:
        main(["-q", *[str(a) for a in argv]])
    return e.value.code, out.getvalue(), err.getvalue()


def cells(sweep: Path) -> dict[str, dict]:
    out = {}
    for p in sorted((sweep / "cells").glob("*.json")):
        c = json.loads(p.read_text())
        out[c["id"]] = {k: v for k, v in c.items() if k not in NOT_DETERMINISTIC}
    return out


@pytest.fixture(scope="module")
def reference(sweep_dataset, tmp_path_factory):
    """The sweep in one process at the jobs' thread count."""
    out = tmp_path_factory.mktemp("reference") / "sweep"
    with pinned_threads(1):
        code, _, err = cli("ablate", sweep_dataset, "--out", out, *TINY)
    assert code == 0, err
    found = cells(out)
    assert len(found) == 16
    return found


@pytest.fixture(scope="module")
def submitit_sweep(sweep_dataset, tmp_path_factory):
    """3 submitit jobs as local processes; job 0 SIGKILLs itself after its first cell, once."""
    out = tmp_path_factory.mktemp("submitit") / "sweep"
    code, stdout, err = cli("ablate", sweep_dataset, "--out", out, *TINY, *SUBMITIT, "--jobs", "3",
                            "--json", env={TEST_SIGKILL_ENV: "0"})
    assert code == 0, err
    return out, json.loads(stdout)


def test_submitit_jobs_give_the_single_process_cells_even_after_a_sigkill(submitit_sweep, reference):
    out, summary = submitit_sweep
    assert cells(out) == reference
    assert summary["cells_computed"] == 16 and summary["retried"] == 1
    assert [j["attempts"] for j in summary["jobs"]] == [2, 1, 1]
    log0 = (out / "logs" / "job_0.log").read_text()
    assert "SIGKILL from the test hook" in log0 and "job 0/3, attempt 2" in log0
    assert re.search(r"job 0/3 done: \d+ cell\(s\) computed, 1 already done", log0)  # resumed
    for i in (1, 2):
        assert "attempt 2" not in (out / "logs" / f"job_{i}.log").read_text()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["executor"] == {**manifest["executor"], "executor": "submitit", "jobs": 3,
                                    "submitit_cluster": "local", "retries": 1}
    # the parent's command line (here pytest's: the CLI runs in this process), not a job's
    assert manifest["provenance"]["command"] == " ".join(sys.argv)
    results = json.loads((out / "results.json").read_text())
    assert len(results["cells"]) == 16


def test_ray_jobs_give_the_single_process_cells_even_after_a_sigkill(sweep_dataset, tmp_path,
                                                                     reference):
    out = tmp_path / "sweep"
    code, stdout, err = cli("ablate", sweep_dataset, "--out", out, *TINY, "--executor", "ray",
                            "--jobs", "3", "--json", env={TEST_SIGKILL_ENV: "1"})
    assert code == 0, err
    summary = json.loads(stdout)  # one JSON document: Ray's worker-died note went to stderr
    assert cells(out) == reference
    assert summary["retried"] == 1 and [j["attempts"] for j in summary["jobs"]] == [1, 2, 1]
    assert "SIGKILL from the test hook" in (out / "logs" / "job_1.log").read_text()
    assert json.loads((out / "manifest.json").read_text())["executor"]["executor"] == "ray"
    import ray

    assert not ray.is_initialized()  # the Ray it started is shut down


def test_a_job_that_keeps_failing_ends_the_sweep_and_another_executor_resumes_it(
        sweep_dataset, tmp_path, reference):
    out = tmp_path / "sweep"
    code, _, err = cli("ablate", sweep_dataset, "--out", out, *TINY, *SUBMITIT, "--jobs", "2",
                       "--retries", "1", env={TEST_SIGKILL_ENV: "1:always"})
    flat = " ".join(err.split())
    assert code == 6, err
    assert "1 job of the sweep failed on every attempt" in flat
    assert "job 1/2 failed 2 times (last: submitit job" in flat and "left no result" in flat
    assert "SIGKILL from the test hook" in err  # the end of its log, in the message
    assert str(out / "logs" / "job_1.log") in flat
    kept = cells(out)
    # job 0 (seed 0's encoder group, seed 0's reference group) finished; job 1 (seed 1's) kept
    # one cell per attempt
    assert {c for c in kept if c.startswith("s0-")} == {c for c in reference if c.startswith("s0-")}
    assert len([c for c in kept if c.startswith("s1-")]) == 2
    assert len(json.loads((out / "results.json").read_text())["cells"]) == len(kept)
    # another executor (this process) resumes only what is missing, from the cached encoder
    with pinned_threads(1):
        code, stdout, err = cli("ablate", sweep_dataset, "--out", out, *TINY, "--json")
    assert code == 0, err
    again = json.loads(stdout)
    assert again["cells_computed"] == 16 - len(kept) and again["cells_skipped"] == len(kept)
    assert again["counters"]["encoder_trainings"] == 0
    assert cells(out) == reference
    assert json.loads((out / "manifest.json").read_text())["executor"]["executor"] == "local"


def test_rerun_runs_the_sweep_again_on_its_executor(submitit_sweep, tmp_path, reference):
    out, _ = submitit_sweep
    code, stdout, err = cli("rerun", out, "--out", tmp_path / "again", "--json")
    assert code == 0, err
    s = json.loads(stdout)
    assert "--executor submitit --jobs 3 --submitit-cluster local" in s["command"]
    assert not s["deterministic_stage"]  # every cell records its evaluation time
    assert cells(tmp_path / "again") == reference
    assert json.loads((tmp_path / "again" / "manifest.json").read_text())["executor"] == \
        json.loads((out / "manifest.json").read_text())["executor"]


@pytest.mark.parametrize("executor, signum", [(SUBMITIT, signal.SIGINT),
                                               (["--executor", "ray"], signal.SIGTERM)],
                         ids=["submitit-SIGINT", "ray-SIGTERM"])
def test_a_signal_cancels_the_submitted_jobs(sweep_dataset, tmp_path, executor, signum):
    """Ctrl-C (130) or SIGTERM (143): every job is cancelled, the finished cells kept. (submitit's
    local cancel() signals the process it started: a shell, had the jobs `setup` lines; ray.init
    replaces this process's SIGTERM handler with one that dies at once.)"""
    out = tmp_path / "sweep"
    slow = [*TINY, "--steps", "400"]  # jobs that are still training when the signal comes
    # (files, not pipes: the jobs inherit them, and a pipe would wait for the last of them)
    stderr = open(tmp_path / "stderr", "w+")
    p = subprocess.Popen([sys.executable, "-m", "holodex_cli", "ablate", str(sweep_dataset),
                          "--out", str(out), *slow, *executor, "--jobs", "2"],
                         stdout=subprocess.DEVNULL, stderr=stderr, text=True)
    logs = [out / "logs" / f"job_{i}.log" for i in range(2)]
    deadline = time.monotonic() + 120
    pids = []
    while time.monotonic() < deadline and len(pids) < 2:  # both jobs have started
        pids = [int(m.group(1)) for log in logs if log.is_file()
                for m in [re.search(r"\(pid (\d+)\)", log.read_text())] if m]
        time.sleep(0.2)
    if len(pids) < 2:
        p.kill()
    assert len(pids) == 2, (tmp_path / "stderr").read_text()
    p.send_signal(signum)
    assert p.wait(timeout=120) == 128 + signum, (tmp_path / "stderr").read_text()
    err = " ".join((tmp_path / "stderr").read_text().split())
    assert f"cancelled the submitted {executor[1]} jobs" in err and "Traceback" not in err, err
    deadline = time.monotonic() + 15  # submitit: SIGINT, then SIGKILL a second later
    while time.monotonic() < deadline and any(_alive(pid) for pid in pids):
        time.sleep(0.2)
    assert not any(_alive(pid) for pid in pids)
    for c in (out / "cells").glob("*.json"):
        json.loads(c.read_text())  # every cell on disk is whole


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is gone for our purposes
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False
