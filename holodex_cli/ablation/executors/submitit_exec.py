"""Jobs through submitit: sbatch on a SLURM cluster, or the same jobs as local processes.

What submitit does that this module works around (submitit 1.5, read in its source):

- its local executor kills a job after ``timeout_min`` minutes, 2 by default (SLURM's default
  ``--time`` is 5 minutes): the jobs get ``slurm_time`` or a day on SLURM, a week locally;
- it starts every submitted local job at once: the loop submits at most ``jobs`` at a time;
- a local job with ``setup`` lines runs under ``sh -c``, and ``cancel()`` signals that shell,
  not the job: local jobs get no setup (each job pins its threads itself);
- with no GPUs requested, a local job sees none (``CUDA_VISIBLE_DEVICES=""``); with
  ``job_gpus`` g, every local job gets GPUs 0..g-1 (SLURM gives each job its own);
- a local job's controller inherits this process's stdout/stderr (and prints a traceback there
  when cancelled): they are SWEEP/logs/submitit/controllers.log while it is started;
- a job that raised is "failed"; one that was killed (SIGKILL, the OOM killer, preemption, a
  time limit) left no result and is "uncompleted": both are retried here. A job that caught
  its own error and returned would be "finished": ``run_job`` lets errors propagate.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import sys
from pathlib import Path
from typing import Any, Iterator

from holodex_cli.ablation.executors.base import DONE, FAILED, RUNNING
from holodex_cli.ablation.executors.job import THREAD_ENV, JobSpec, run_job
from holodex_cli.ablation.executors.settings import (MISSING_EXTRA, ExecutorConfig, cpu_share,
                                                     machine_cpus)
from holodex_cli.errors import UsageError

log = logging.getLogger(__name__)
LOCAL_RESULT_WAIT_S = 1  # submitit waits 15 s for the result file of a job that left none


def require_submitit(config: ExecutorConfig | None = None) -> Any:
    """submitit (UsageError naming the extra where it is missing, or where `slurm` is asked for
    on a machine without SLURM)."""
    try:
        import submitit
    except ImportError:
        raise UsageError(MISSING_EXTRA.format(executor="submitit", module="submitit")) from None
    if config is not None and config.submitit_cluster == "slurm" and shutil.which("srun") is None:
        raise UsageError("`submitit_cluster` slurm: no SLURM here (no srun on PATH); run on the "
                         "cluster's login node, or use `submitit_cluster` local")
    return submitit


class SubmititEngine:
    name = "submitit"

    def __init__(self, config: ExecutorConfig, folder: Path):
        submitit = require_submitit()
        cluster = None if config.submitit_cluster == "auto" else config.submitit_cluster
        try:
            # one flat folder (files named by job id): with "%j" in it the local controller makes
            # "%j" itself and opens <id>/<id>_0_log.out before the parent has made <id>/, which
            # under load lost jobs at their start (FileNotFoundError in controllers.log)
            self.executor = submitit.AutoExecutor(folder=Path(folder), cluster=cluster)
        except (RuntimeError, ValueError) as e:  # "slurm" forced where there is no srun
            raise UsageError(f"`submitit_cluster` {config.submitit_cluster}: {e}") from None
        self.cluster = self.executor.cluster
        self.folder = Path(folder)
        if self.cluster == "slurm":
            self.threads = config.job_cpus  # None: the job's own CPUs (its cpus-per-task)
        else:
            self.threads = cpu_share(config, machine_cpus())
            if self.cluster not in ("local", "debug"):
                log.warning("submitit chose the %s cluster; its settings are not checked here",
                            self.cluster)
        self.name = f"submitit ({self.cluster})"
        if config.submitit_cluster == "auto" and self.cluster == "local":
            log.warning("no SLURM here (no srun on PATH): submitit runs the jobs as processes on "
                        "this machine (`submitit_cluster` local says so and hides this note)")
        params: dict[str, Any] = {
            "name": "holodex-ablate", "timeout_min": config.time_limit_min(self.cluster),
            "nodes": 1, "tasks_per_node": 1, "gpus_per_node": int(config.job_gpus),
            "stderr_to_stdout": True}
        if self.cluster == "slurm" and self.threads:
            # every job's threads before Python starts (the job sets them again itself). Not
            # for local jobs: with `setup`, submitit starts them through `sh -c`, and cancel()
            # then signals the shell, which leaves the job running
            params["slurm_setup"] = [f"export {k}={self.threads}" for k in THREAD_ENV]
        if config.job_cpus:
            params["cpus_per_task"] = int(config.job_cpus)
        if self.cluster == "slurm":
            if config.slurm_partition:
                params["slurm_partition"] = config.slurm_partition
            if config.slurm_mem:
                params["slurm_mem"] = str(config.slurm_mem)
            if config.slurm_param:
                params["slurm_additional_parameters"] = dict(config.slurm_param)
        elif config.slurm_param or config.slurm_partition or config.slurm_mem:
            log.warning("submitit runs the jobs as %s processes: the SLURM settings are not used",
                        self.cluster)
        try:
            self.executor.update_parameters(**params)
        except (NameError, ValueError, TypeError, AssertionError) as e:
            raise UsageError(f"submitit refused the job settings: {e}") from None

    def submit(self, spec: JobSpec) -> Any:
        try:
            with _output_into(self.folder / "controllers.log", self.cluster == "local"):
                job = self.executor.submit(run_job, spec)
        except Exception as e:  # sbatch's refusal (partition, time limit, account): one line
            text = str(e).strip().splitlines()
            raise UsageError(f"submitit could not submit {spec.name}: "
                             f"{text[-1] if text else type(e).__name__}") from None
        if self.cluster == "local":  # (its result file is written before the process exits)
            job._results_timeout_s = LOCAL_RESULT_WAIT_S
        log.info("%s is submitit job %s (%s)", spec.name, job.job_id, self.cluster)
        return job

    def poll(self, job: Any) -> tuple[str, Any]:
        try:
            if not job.done():
                return RUNNING, None
        except Exception as e:  # noqa: BLE001 - sacct hiccups: ask again next time
            log.debug("submitit job %s: state unknown (%s)", job.job_id, e)
            return RUNNING, None
        error = job.exception()  # a FailedJobError (it raised) or UncompletedJobError (killed)
        if error is not None:
            return FAILED, f"submitit job {job.job_id} {_reason(error)}\n{error}"
        return DONE, job.result()

    def cancel(self, job: Any) -> None:
        job.cancel(check=False)

    def close(self) -> None:
        pass


@contextlib.contextmanager
def _output_into(path: Path, active: bool) -> Iterator[None]:
    """A local job's controller process inherits this process's stdout and stderr, and prints
    its tracebacks there when cancelled: while submitting, they are ``path`` instead."""
    if not active:
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    with open(path, "ab") as f:
        saved = [(fd, os.dup(fd)) for fd in (1, 2)]
        try:
            for fd, _ in saved:
                os.dup2(f.fileno(), fd)
            yield
        finally:
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)


def _reason(error: Exception) -> str:
    """One line: the exception the job raised, or that it left no result (it was killed)."""
    text = str(error)
    if type(error).__name__ == "FailedJobError" and text.count("-" * 22) >= 2:
        trace = [ln for ln in text.split("-" * 22)[1].splitlines() if ln.strip()]
        return f"raised {trace[-1].strip()}" if trace else "raised an error"
    return ("left no result: it was killed (SIGKILL, out of memory, preempted or past its time "
            "limit) or could not start")
