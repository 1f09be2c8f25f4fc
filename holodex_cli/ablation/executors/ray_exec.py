"""Jobs as Ray tasks: on the cluster at ``ray_address``, or on a Ray started here for the sweep.

Each job is one task declaring its CPUs and GPUs as Ray resources (Ray then runs as many at once
as fit, and gives each its own GPUs). Ray's own task retries are off (``max_retries=0``): the
shared loop retries, so a job's attempts, logs and resume are the same on every engine. A Ray
this module started is shut down when the sweep ends, and quiet meanwhile (no dashboard, the
workers' output stays in their logs: each job writes SWEEP/logs/job_<i>.log itself).

On a remote cluster the dataset and the sweep directory must be on a file system every node
sees, at the same path.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
from typing import Any, Iterator

from holodex_cli.ablation.executors.base import DONE, FAILED, RUNNING
from holodex_cli.ablation.executors.job import JobSpec, run_job
from holodex_cli.ablation.executors.settings import (MISSING_EXTRA, ExecutorConfig, cpu_share,
                                                     machine_cpus)
from holodex_cli.errors import UsageError

log = logging.getLogger(__name__)
OBJECT_STORE_BYTES = 128 * 1024 ** 2  # a local Ray's object store: the jobs pass small dicts


def require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise UsageError(MISSING_EXTRA.format(executor="ray", module="ray")) from None
    return ray


class RayEngine:
    name = "ray"

    def __init__(self, config: ExecutorConfig):
        ray = require_ray()
        self.ray = ray
        self.started = False
        # Ray's driver prints a lost worker's obituary on stdout, from a thread ("(raylet) A
        # worker died ..."): while Ray runs here, stdout is stderr, so that --json stays one
        # document on stdout (close() puts it back)
        self._stdout = sys.stdout
        sys.stdout = sys.stderr
        try:
            cpus_total, gpus_total = self._start(config)
        except BaseException:
            self.close()
            raise
        log.info("Ray: %d CPU(s), %d GPU(s); %d CPU(s) and %d GPU(s) per job", cpus_total,
                 gpus_total, self.threads, config.job_gpus)

    def _start(self, config: ExecutorConfig) -> tuple[int, int]:
        ray = self.ray
        quiet = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False,
                 "logging_level": logging.WARNING}
        if ray.is_initialized():  # a caller's own Ray (a notebook, a test): used as it is
            pass
        elif config.ray_address:
            try:
                with _keep_signal_handlers():
                    ray.init(address=config.ray_address, **quiet)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise UsageError(f"`ray_address` {config.ray_address}: cannot connect ({e})") from None
            self.started = True
        else:
            with _keep_signal_handlers():
                ray.init(address="local", num_cpus=machine_cpus(),
                         object_store_memory=OBJECT_STORE_BYTES, **quiet)
            self.started = True
        resources = ray.cluster_resources()
        cpus_total, gpus_total = int(resources.get("CPU", 0)), int(resources.get("GPU", 0))
        # on a Ray started here: an equal share of its CPUs; on a cluster: one, unless told
        self.threads = (cpu_share(config, cpus_total) if not config.ray_address
                        else int(config.job_cpus or 1))
        if self.threads > cpus_total or config.job_gpus > gpus_total:
            raise UsageError(f"each job asks for {self.threads} CPU(s) and {config.job_gpus} "
                             f"GPU(s) (`job_cpus`, `job_gpus`); the Ray cluster has "
                             f"{cpus_total} and {gpus_total}: no job could ever start")
        self.remote = ray.remote(num_cpus=self.threads, num_gpus=config.job_gpus,
                                 max_retries=0)(run_job)
        return cpus_total, gpus_total

    def submit(self, spec: JobSpec) -> Any:
        return self.remote.remote(spec)

    def poll(self, ref: Any) -> tuple[str, Any]:
        ready, _ = self.ray.wait([ref], timeout=0)
        if not ready:
            return RUNNING, None
        try:
            return DONE, self.ray.get(ref)
        except self.ray.exceptions.RayError as e:  # the task raised, or its worker died
            return FAILED, f"Ray task {_reason(e)}\n{e}"

    def cancel(self, ref: Any) -> None:
        self.ray.cancel(ref, force=True)

    def close(self) -> None:
        try:
            if self.started:
                self.started = False
                self.ray.shutdown()
        finally:
            if self._stdout is not None:
                sys.stdout, self._stdout = self._stdout, None


@contextlib.contextmanager
def _keep_signal_handlers() -> Iterator[None]:
    """ray.init installs its own SIGTERM handler in this process (it prints a stack and dies):
    put the caller's back, so that SIGTERM unwinds like Ctrl-C and the jobs are cancelled."""
    main = threading.current_thread() is threading.main_thread()
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
    try:
        yield
    finally:
        for s, handler in before.items():
            if handler is not None:
                signal.signal(s, handler)


def _reason(error: Exception) -> str:
    """One line: what the task raised, or that its worker died (SIGKILL, out of memory)."""
    cause = getattr(error, "cause", None)
    if cause is not None and not isinstance(cause, type(error)):
        return f"raised {type(cause).__name__}: {str(cause).strip().splitlines()[0] if str(cause).strip() else ''}"
    name = type(error).__name__
    if "Crashed" in name or "Died" in name or "Unavailable" in name or "OutOfMemory" in name:
        return f"lost its worker ({name}: killed by a signal, out of memory, or its node left)"
    lines = [ln for ln in str(error).splitlines() if ln.strip()]
    return f"failed ({name}: {lines[-1].strip() if lines else ''})"
