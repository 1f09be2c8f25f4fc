"""A sweep as N jobs: plan, write the manifest, submit, watch, retry, collect, cancel.

Job i of N runs ``run_sweep(..., shard=(i, N))`` into the one sweep directory (the existing
sharding: each encoder is trained in exactly one job; cells are written atomically one file per
cell, so jobs on a shared file system never step on each other). This module is the loop every
engine shares; an engine (``submitit_exec``, ``ray_exec``) only submits, polls and cancels.

- The parent resolves the config and writes the manifest first (with the executor settings,
  ``executor``), so a bad option fails here in one line, before anything is submitted.
- Only jobs with cells left are submitted, at most ``jobs`` at a time; a job that fails (an
  error, SIGKILL, preemption, a time limit, or returning without its cells on disk) is submitted
  again up to ``retries`` times and resumes from its finished cells.
- Progress: groups done / running / failed, counted from the cells on disk.
- A job that keeps failing ends the sweep (``JobsFailed``, once the other jobs are done) with the
  last lines of its log (``SWEEP/logs/job_<i>.log``); every finished cell is kept.
- An interrupt (Ctrl-C, SIGTERM) cancels every submitted job on the way out.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import sys
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any, Callable, Protocol

from holodex_cli.ablation.config import SweepConfig
from holodex_cli.ablation.executors.job import TEST_SIGKILL_ENV, JobSpec, job_log_path
from holodex_cli.ablation.executors.settings import ExecutorConfig
from holodex_cli.ablation.grid import Group, build_groups, shard_groups
from holodex_cli.ablation.store import SweepStore
from holodex_cli.artifacts import MANIFEST, write_json
from holodex_cli.errors import EXIT_TRAINING, HolodexError, on_interrupt
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.words import count

log = logging.getLogger(__name__)

RUNNING, DONE, FAILED = "running", "done", "failed"
POLL_S = 1.0  # seconds between polls of the engine (submitit caches sacct) and of the cells
LOG_TAIL = 12  # lines of a failed job's log in the error


class JobsFailed(HolodexError):
    """Jobs of a sweep failed on every attempt; the cells they and the others finished are kept
    (the same command resumes). Exit 6, as a training that failed keeps its last checkpoint."""

    exit_code = EXIT_TRAINING


class Engine(Protocol):
    """What the loop needs of a job engine."""

    name: str
    threads: int | None  # torch/FAISS threads per job (None: the CPUs the job is given)

    def submit(self, spec: JobSpec) -> Any:
        """Start ``spec``; a handle for ``poll`` and ``cancel``."""

    def poll(self, handle: Any) -> tuple[str, Any]:
        """(RUNNING, None), (DONE, the job's summary) or (FAILED, what the engine says why)."""

    def cancel(self, handle: Any) -> None: ...

    def close(self) -> None:
        """Release the engine (shut down what it started)."""


@dataclasses.dataclass
class Plan:
    """The resolved sweep: its groups, the store, and which job takes which groups."""

    store: SweepStore
    config: SweepConfig  # resolved against the dataset
    groups: list[Group]
    fields: dict[str, Any]
    resumed: bool
    jobs: int

    def shard(self, index: int) -> list[Group]:
        return shard_groups(self.groups, (index, self.jobs))

    def done_cells(self) -> set[str]:
        cells = self.store.path / "cells"
        return {p.stem for p in cells.glob("*.json")} if cells.is_dir() else set()

    def missing(self, index: int, done: set[str] | None = None) -> list[str]:
        done = self.done_cells() if done is None else done
        return [c.id for g in self.shard(index) for c in g.cells if c.id not in done]

    @property
    def grid_cells(self) -> set[str]:
        return {c.id for g in self.groups for c in g.cells}


def manifest_fields(dataset_path: Path, config: SweepConfig, command: str
                    ) -> tuple[SweepConfig, list, dict[str, Any]]:
    """(resolved config, sizes, the manifest's fields) exactly as ``runner.run_sweep`` writes them."""
    from holodex_cli.ablation.runner import sweep_fields

    _, config, sizes, _, fields = sweep_fields(dataset_path, config, command)
    return config, sizes, fields


def plan_sweep(dataset_path: Path, out: Path, config: SweepConfig, executor: ExecutorConfig, *,
               overwrite: bool, command: str) -> Plan:
    """Resolve the config, create or resume the sweep and record the executor in its manifest."""
    resolved, sizes, fields = manifest_fields(dataset_path, config, command)
    fields["executor"] = executor.record()
    store, resumed = SweepStore.create_or_resume(out, fields, overwrite=overwrite)
    if resumed:  # create_or_resume keeps the old entry: this run's settings instead
        store.manifest["executor"] = executor.record()
        write_json(store.path / MANIFEST, store.manifest)
    return Plan(store=store, config=resolved, groups=build_groups(resolved, sizes), fields=fields,
                resumed=resumed, jobs=executor.jobs)


def log_tail(path: Path, lines: int = LOG_TAIL) -> list[str]:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 64 * 1024))
            text = f.read().decode("utf-8", "replace")
    except OSError:
        return []
    return [ln.rstrip() for ln in text.splitlines() if ln.strip()][-lines:]


def run_jobs(engine: Engine, specs: list[JobSpec], *, retries: int, limit: int,
             plan: Plan, on_poll: Callable[[dict, dict, Counter], None] = lambda *a: None,
             poll_s: float = POLL_S) -> tuple[dict[int, Any], dict[int, str], Counter]:
    """Submit ``specs`` (at most ``limit`` at once), poll them, resubmit failures up to
    ``retries`` times. ({index: summary} of the jobs that finished, {index: why} of those that
    failed every attempt, {index: failed attempts}). Cancels what runs when interrupted."""
    queue, running = deque(specs), {}
    results: dict[int, Any] = {}
    failures: dict[int, str] = {}
    failed_attempts: Counter = Counter()
    try:
        while queue or running:
            while queue and len(running) < limit:
                spec = queue.popleft()
                spec = dataclasses.replace(spec, attempt=failed_attempts[spec.index])
                log.info("%s: submitting (attempt %d) to %s", spec.name, spec.attempt + 1,
                         engine.name)
                running[spec.index] = (spec, engine.submit(spec))
            on_poll(running, failures, failed_attempts)
            time.sleep(poll_s)
            for index, (spec, handle) in list(running.items()):
                state, value = engine.poll(handle)
                if state == RUNNING:
                    continue
                del running[index]
                if state == DONE:
                    missing = plan.missing(index)
                    if not missing:
                        results[index] = value
                        log.info("%s finished", spec.name)
                        continue
                    value = (f"it ended without error but {count(len(missing), 'cell')} of its "
                             f"shard are not on disk (first: {missing[0]})")
                failed_attempts[index] += 1
                why = _first_line(value)
                if failed_attempts[index] <= retries:
                    log.warning("%s failed (%s); submitting it again (retry %d of %d), it resumes "
                                "from its finished cells", spec.name, why, failed_attempts[index],
                                retries)
                    queue.append(spec)
                else:
                    log.warning("%s failed on every attempt (%s)", spec.name, why)
                    failures[index] = str(value)
        on_poll(running, failures, failed_attempts)
    except BaseException:
        for spec, handle in running.values():
            try:
                engine.cancel(handle)
                log.info("%s: cancelled", spec.name)
            except Exception:  # noqa: BLE001 - cancel the others all the same
                log.warning("%s: could not cancel it", spec.name, exc_info=True)
        raise
    return results, failures, failed_attempts


def _progress_fields(plan: Plan, running: dict, failures: dict) -> tuple[int, dict[str, Any]]:
    done = plan.done_cells()
    groups_done = {g.id for g in plan.groups if all(c.id in done for c in g.cells)}
    running_groups = {g.id for i in running for g in plan.shard(i)} - groups_done
    failed_groups = {g.id for i in failures for g in plan.shard(i)} - groups_done
    return len(done & plan.grid_cells), {
        "groups": f"{len(groups_done)}/{len(plan.groups)} done, {len(running_groups)} running, "
                  f"{len(failed_groups)} failed", "jobs": f"{len(running)} running"}


def make_engine(executor: ExecutorConfig, plan: Plan) -> Engine:
    if executor.executor == "submitit":
        from holodex_cli.ablation.executors.submitit_exec import SubmititEngine

        return SubmititEngine(executor, plan.store.path / "logs" / "submitit")
    if executor.executor == "ray":
        from holodex_cli.ablation.executors.ray_exec import RayEngine

        return RayEngine(executor)
    raise ValueError(f"no job engine for executor {executor.executor!r}")


def check_engine(executor: ExecutorConfig) -> None:
    """UsageError (what to install) where the executor's package is missing, before any work."""
    if executor.executor == "submitit":
        from holodex_cli.ablation.executors.submitit_exec import require_submitit

        require_submitit(executor)
    elif executor.executor == "ray":
        from holodex_cli.ablation.executors.ray_exec import require_ray

        require_ray()


def run_distributed(dataset_path: str | Path, out: str | Path, config: SweepConfig,
                    executor: ExecutorConfig, *, overwrite: bool = False,
                    progress: ProgressFactory = null_progress, command: str | None = None,
                    poll_s: float = POLL_S) -> dict[str, Any]:
    """Run the sweep as ``executor.jobs`` jobs on ``executor.executor``; a summary with
    ``run_sweep``'s keys (over the whole grid) and one entry per job."""
    t_start = time.perf_counter()
    executor.validate(device=config.device)
    check_engine(executor)
    dataset_path, out = Path(dataset_path).resolve(), Path(out).resolve()
    command = command if command is not None else " ".join(sys.argv)
    plan = plan_sweep(dataset_path, out, config, executor, overwrite=overwrite, command=command)
    done_before = plan.done_cells() & plan.grid_cells
    todo_jobs = [i for i in range(executor.jobs) if plan.missing(i, done_before)]
    if len(plan.groups) < executor.jobs:
        log.warning("the grid has %s: %d of the %d jobs have nothing to do", count(len(plan.groups), "group"),
                    executor.jobs - len(plan.groups), executor.jobs)
    log.info("%s in the grid, %d already done; %s to run on %s",
             count(len(plan.grid_cells), "cell"), len(done_before), count(len(todo_jobs), "job"),
             executor.executor)
    results: dict[int, Any] = {}
    failures: dict[int, str] = {}
    attempts: Counter = Counter()
    if todo_jobs:
        engine = make_engine(executor, plan)
        specs = [JobSpec(index=i, jobs=executor.jobs, dataset=str(dataset_path), out=str(out),
                         config=dataclasses.asdict(config), command=command,
                         threads=engine.threads, test_sigkill=os.environ.get(TEST_SIGKILL_ENV))
                 for i in todo_jobs]
        total = len(plan.grid_cells) - len(done_before)
        try:
            with on_interrupt(lambda: _kept(plan, executor)), \
                    progress("ablate", total=total, unit="cell") as task:
                shown = [len(done_before)]

                def on_poll(running: dict, fails: dict, failed: Counter) -> None:
                    n, fields = _progress_fields(plan, running, fails)
                    task.advance(n - shown[0], **fields)
                    shown[0] = n

                results, failures, attempts = run_jobs(
                    engine, specs, retries=executor.retries, limit=executor.jobs, plan=plan,
                    on_poll=on_poll, poll_s=poll_s)
        finally:
            engine.close()
    store = SweepStore.open(out)
    results_path = store.write_results()
    done_after = plan.done_cells() & plan.grid_cells
    if failures:
        raise JobsFailed(_failure_message(plan, failures, attempts, done_after), path=out)
    return _summary(plan, executor, results, attempts, todo_jobs, done_before, done_after,
                    results_path, time.perf_counter() - t_start)


def _kept(plan: Plan, executor: ExecutorConfig) -> str:
    done = plan.done_cells() & plan.grid_cells
    return (f"cancelled the submitted {executor.executor} jobs; {len(done)} of "
            f"{count(len(plan.grid_cells), 'finished cell')} kept in {plan.store.path} (the same "
            f"command resumes it)")


def _failure_message(plan: Plan, failures: dict[int, str], attempts: Counter,
                     done: set[str]) -> str:
    parts = []
    for index, why in sorted(failures.items()):
        path = job_log_path(plan.store.path, index)
        tail = log_tail(path) or [ln for ln in why.strip().splitlines() if ln.strip()][-LOG_TAIL:]
        parts.append(f"job {index}/{plan.jobs} failed {count(attempts[index], 'time')} "
                     f"(last: {_first_line(why)}); "
                     f"the end of {path}:\n" + "\n".join(f"    {ln}" for ln in tail))
    head = (f"{count(len(failures), 'job')} of the sweep failed on every attempt; "
            f"{len(done)} of {count(len(plan.grid_cells), 'cell')} are finished and kept "
            f"(run the same command again to resume)")
    return head + "\n" + "\n".join(parts)


def _first_line(value: Any) -> str:
    lines = [ln.strip() for ln in str(value).splitlines() if ln.strip()]
    return lines[0] if lines else "no reason given"


def _summary(plan: Plan, executor: ExecutorConfig, results: dict[int, Any], attempts: Counter,
             todo_jobs: list[int], done_before: set[str], done_after: set[str],
             results_path: Path, wall_s: float) -> dict[str, Any]:
    counters: Counter = Counter()
    timings: Counter = Counter()
    for s in results.values():
        counters.update(s.get("counters", {}))
        timings.update(s.get("timings_s", {}))
    jobs = [{"job": i, "attempts": attempts[i] + 1, "log": str(job_log_path(plan.store.path, i)),
             "cells_computed": results[i]["cells_computed"], "wall_s": results[i]["wall_s"]}
            for i in todo_jobs if i in results]
    return {
        "sweep": str(plan.store.path),
        "results": str(results_path),
        "resumed": plan.resumed,
        "shard": None,
        "executor": executor.record(),
        "jobs": jobs,
        "retried": sum(attempts.values()),
        "cells_in_grid": len(plan.grid_cells),
        "cells_in_shard": len(plan.grid_cells),
        "cells_computed": len(done_after - done_before),
        "cells_skipped": len(done_before),
        "cells_on_disk": len(plan.store.cells()),
        "groups": len(plan.groups),
        # of each job's last (successful) attempt: a failed attempt's work is not counted
        "counters": {k: int(counters.get(k, 0)) for k in
                     ("encoder_trainings", "embedding_passes", "reference_embedding_passes",
                      "bc_trainings", "bc_rep_head_trainings", "sim_evaluations",
                      "sim_reference_evaluations", "policy_exports")},
        "timings_s": {k: round(v, 3) for k, v in sorted(timings.items())},  # summed over jobs
        "wall_s": round(wall_s, 3),
        "sim": plan.fields["sim"],
        "sizes": plan.fields["sizes"],
    }
