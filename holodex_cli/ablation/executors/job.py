"""One job of a sweep, as it runs on a SLURM node, in a Ray worker or a local process: shard i/n
of the sweep's groups into the shared sweep directory, its threads held to the job's share, its
own log in ``SWEEP/logs/job_<i>.log`` (whatever the engine keeps besides).

``run_job`` lets every error propagate: an engine retries only a job that failed, and a job
that caught its own error and returned normally would look finished (the parent also checks
that a finished job's cells are on disk). The parent writes the sweep's manifest before any job
starts (``base.plan_sweep``); a job only resumes it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

log = logging.getLogger(__name__)

LOGS = "logs"
# Test-only hook (tests/ablation/test_executors.py): "I" makes job I SIGKILL itself right after
# its first finished cell on its first attempt, "I:always" on every attempt. Unset, it does
# nothing; nothing but the tests sets it.
TEST_SIGKILL_ENV = "HOLODEX_TEST_SIGKILL_JOB"
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass(frozen=True)
class JobSpec:
    """Everything a job needs (plain data: it is pickled to the engine and back)."""

    index: int
    jobs: int
    dataset: str
    out: str
    config: dict[str, Any]  # SweepConfig as the user gave it (each job resolves it the same way)
    command: str  # the parent's command line: the manifest's provenance stays the user's
    threads: int | None = None  # None: the CPUs this process may use (SLURM's cpus-per-task)
    attempt: int = 0
    test_sigkill: str | None = None  # TEST_SIGKILL_ENV's value in the parent

    @property
    def name(self) -> str:
        return f"job {self.index}/{self.jobs}"

    @property
    def log_path(self) -> Path:
        return job_log_path(self.out, self.index)


def job_log_path(out: str | Path, index: int) -> Path:
    return Path(out) / LOGS / f"job_{index}.log"


def run_job(spec: JobSpec) -> dict[str, Any]:
    """Run shard ``spec.index``/``spec.jobs`` of the sweep; its ``run_sweep`` summary."""
    with job_log(spec.log_path, f"{spec.name}, attempt {spec.attempt + 1}"):
        threads = spec.threads or _affinity()
        with pinned_threads(threads):
            from holodex_cli.ablation.config import SweepConfig
            from holodex_cli.ablation.runner import run_sweep

            log.info("%s on %s (pid %d): %d thread(s), sweep %s", spec.name, socket.gethostname(),
                     os.getpid(), threads, spec.out)
            summary = run_sweep(spec.dataset, spec.out, SweepConfig.from_dict(spec.config),
                                shard=(spec.index, spec.jobs), progress=_log_progress(spec),
                                command=spec.command)
            log.info("%s done: %d cell(s) computed, %d already done, %.1f s", spec.name,
                     summary["cells_computed"], summary["cells_skipped"], summary["wall_s"])
            return summary


def _affinity() -> int:
    from holodex_cli.ablation.executors.settings import machine_cpus

    return machine_cpus()


@contextlib.contextmanager
def job_log(path: Path, title: str) -> Iterator[None]:
    """Append everything the job says to ``path``: its log records, Python's stdout/stderr and
    the file descriptors 1 and 2 (native libraries' messages); put them back afterwards (a Ray
    worker runs the next task in the same process). An error's traceback is written there too."""
    path.parent.mkdir(parents=True, exist_ok=True)
    f = open(path, "a", buffering=1, encoding="utf-8")
    f.write(f"==== holodex ablate {title}: {time.strftime('%Y-%m-%d %H:%M:%S')} ====\n")
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved_fds = []
    with contextlib.suppress(OSError):  # no fd 1/2 at all (rare daemons): Python's streams only
        for fd in (1, 2):
            saved_fds.append((fd, os.dup(fd)))
            os.dup2(f.fileno(), fd)
    handler = logging.StreamHandler(f)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s",
                                           "%H:%M:%S"))
    root = logging.getLogger()
    level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    quiet = logging.getLogger("faiss.loader")  # which CPU build it tried, at INFO, every job
    quiet_level = quiet.level
    quiet.setLevel(logging.WARNING)
    old = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = f
    try:
        yield
    except BaseException as e:
        f.write(f"job failed: {type(e).__name__}: {e}\n{traceback.format_exc()}")
        raise
    finally:
        sys.stdout, sys.stderr = old
        root.removeHandler(handler)
        root.setLevel(level)
        quiet.setLevel(quiet_level)
        f.flush()
        for fd, copy in saved_fds:
            os.dup2(copy, fd)
            os.close(copy)
        f.close()


@contextlib.contextmanager
def pinned_threads(n: int) -> Iterator[None]:
    """torch and FAISS at ``n`` threads for the whole job (``threads.capped``: the encoder
    trainer would otherwise size its threads from every core of the node, which N jobs sharing
    it would each take), and the thread variables of any process a stage starts."""
    from holodex_cli.threads import capped

    env = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update({k: str(n) for k in THREAD_ENV})
    try:
        with capped(n):
            yield
    finally:
        for k, v in env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _LogTask:
    """A progress task that writes a line per finished cell (the sweep's task) to the log."""

    def __init__(self, spec: JobSpec, description: str, total: float | None, unit: str):
        self.spec, self.description, self.total, self.unit = spec, description, total, unit
        self.done = 0.0
        self.cells = unit == "cell"
        self.eta: float | None = None

    def advance(self, amount: float = 1, **fields: Any) -> None:
        self.done += amount
        if self.cells:
            eta = f", eta {self.eta:.0f} s" if self.eta is not None else ""
            log.info("cell %s finished (%d/%d of this job%s)", fields.get("cell", "?"), self.done,
                     self.total or 0, eta)
            _test_sigkill(self.spec)

    def set_total(self, total: float | None) -> None:
        self.total = total

    def set_eta(self, seconds: float | None) -> None:
        self.eta = seconds


def _log_progress(spec: JobSpec):
    @contextlib.contextmanager
    def factory(description: str = "", total: float | None = None,
                unit: str = "it") -> Iterator[_LogTask]:
        t0 = time.perf_counter()
        if unit != "cell":
            log.info("%s ...", description)
        task = _LogTask(spec, description, total, unit)
        yield task
        if unit != "cell":
            log.info("%s: %.0f %s in %.1f s", description, task.done, unit,
                     time.perf_counter() - t0)

    return factory


def _test_sigkill(spec: JobSpec) -> None:
    """The tests' way to kill a job mid-run the hard way (TEST_SIGKILL_ENV)."""
    if not spec.test_sigkill:
        return
    index, _, when = spec.test_sigkill.partition(":")
    if index.strip() == str(spec.index) and (when == "always" or spec.attempt == 0):
        log.warning("%s: SIGKILL from the test hook %s", spec.name, TEST_SIGKILL_ENV)
        logging.getLogger().handlers[-1].flush()
        os.kill(os.getpid(), signal.SIGKILL)
