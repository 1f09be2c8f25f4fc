"""`ablate --executor`: settings, missing extras, the shared job loop and the sbatch script, with
no job run (tests/ablation/test_executors_runs.py runs real jobs)."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import stat
import sys
from collections import Counter

import pytest

from holodex_cli.ablation.executors import base
from holodex_cli.ablation.executors.job import JobSpec
from holodex_cli.ablation.executors.settings import (ExecutorConfig, parse_slurm_params,
                                                     slurm_minutes)
from holodex_cli.cli import main
from holodex_cli.commands._config import SAVED
from holodex_cli.errors import UsageError

TINY = ["--algos", "byol", "--policies", "vinn,bc-rep", "--demos", "1,all", "--seeds", "1",
        "--k", "1", "--backbone", "small", "--image-size", "32", "--steps", "2",
        "--batch-size", "8", "--head-dim", "16", "--bc-steps", "2", "--sim-episodes", "0"]


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main(["-q", *[str(a) for a in argv]])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


@pytest.mark.parametrize("text, minutes", [("90", 90), ("1:30", 2), ("02:00:00", 120),
                                           ("1-0", 1440), ("1-12:30", 2190), ("0:0:59", 1)])
def test_slurm_times_are_sbatch_formats(text, minutes):
    assert slurm_minutes(text) == minutes


@pytest.mark.parametrize("text", ["", "ten", "1:2:3:4", "-5", "0", "1-x"])
def test_bad_slurm_times_are_refused(text):
    with pytest.raises(UsageError, match="`slurm_time`"):
        slurm_minutes(text)


def test_slurm_params_are_sbatch_options():
    assert parse_slurm_params(["account=lab", "--qos=high", "exclusive", "mail-type=END"]) == \
        {"account": "lab", "qos": "high", "exclusive": True, "mail_type": "END"}
    with pytest.raises(UsageError, match="KEY=VALUE"):
        parse_slurm_params(["=x"])


@pytest.mark.parametrize("argv, message", [
    (["--jobs", "2"], "--jobs 2 needs --executor submitit or ray"),
    (["--executor", "dask"], "unknown executor 'dask' in --executor"),
    (["--executor", "ray", "--jobs", "0"], "--jobs must be >= 1"),
    (["--executor", "ray", "--slurm-partition", "gpu"], "--slurm-partition is a setting of --executor submitit"),
    (["--executor", "submitit", "--ray-address", "auto"], "--ray-address is a setting of --executor ray"),
    (["--executor", "submitit", "--slurm-mem", "lots"], "--slurm-mem must look like a SLURM memory size"),
    (["--executor", "ray", "--jobs", "2", "--device", "cuda"], "--device cuda with --executor ray needs --job-gpus >= 1"),
    (["--executor", "ray", "--jobs", "2", "--shard", "0/2"], "give one or the other"),
])
def test_bad_executor_options_exit_3_in_one_line_before_any_work(sweep_dataset, tmp_path, capsys,
                                                                 argv, message):
    code, out, err = run(capsys, "ablate", sweep_dataset, "--out", tmp_path / "sw", *TINY, *argv)
    assert code == 3 and out == "" and message in " ".join(err.split()), err
    assert not (tmp_path / "sw").exists()


@pytest.mark.skipif(shutil.which("srun") is not None, reason="this machine has SLURM")
def test_slurm_asked_for_where_there_is_none(sweep_dataset, tmp_path, capsys):
    pytest.importorskip("submitit")
    code, _, err = run(capsys, "ablate", sweep_dataset, "--out", tmp_path / "sw", *TINY,
                       "--executor", "submitit", "--submitit-cluster", "slurm", "--jobs", "2")
    assert code == 3 and "--submitit-cluster slurm: no SLURM here (no srun on PATH)" in err
    assert not (tmp_path / "sw").exists()


@pytest.mark.parametrize("executor, module", [("submitit", "submitit"), ("ray", "ray")])
def test_a_missing_extra_says_what_to_install(sweep_dataset, tmp_path, capsys, monkeypatch,
                                              executor, module):
    monkeypatch.setitem(sys.modules, module, None)  # `import module` now raises ImportError
    code, out, err = run(capsys, "ablate", sweep_dataset, "--out", tmp_path / "sw", *TINY,
                         "--executor", executor, "--jobs", "2")
    assert code == 3 and out == ""
    assert err.strip() == (f"error: the {executor} executor needs {module}: pip install "
                           f'"holodex-vinn[cluster]"')
    assert not (tmp_path / "sw").exists()  # nothing written before the check


def test_a_rerun_runs_where_the_sweep_ran():
    rerun_options = SAVED["sweep"].rerun_options
    settings = ExecutorConfig(executor="submitit", jobs=8, job_gpus=1, job_cpus=8,
                              submitit_cluster="slurm", slurm_partition="gpu", slurm_time="12:00:00",
                              slurm_param={"account": "lab", "exclusive": True}).record()
    options = rerun_options({"executor": settings, "provenance": {"command": "holodex ablate d"}})
    assert options == ("--executor", "submitit", "--jobs", "8", "--job-cpus", "8", "--job-gpus", "1",
                       "--submitit-cluster", "slurm", "--slurm-partition", "gpu", "--slurm-time",
                       "12:00:00", "--slurm-param", "account=lab", "--slurm-param", "exclusive")
    assert rerun_options({"executor": ExecutorConfig().record(), "provenance": {}}) == ()
    assert rerun_options({"provenance": {"command": "holodex ablate ds --out s --shard 1/4"}}) == \
        ("--shard", "1/4")


# -- the shared loop, with a scripted engine --------------------------------------------------
class _Plan:
    missing_cells: dict[int, list[str]] = {}

    def missing(self, index, done=None):
        return self.missing_cells.get(index, [])


class _Engine:
    """Each job's polls follow a script: "r" running, "d" done, "f" failed, "!" Ctrl-C."""

    name, threads = "fake", 1

    def __init__(self, scripts):
        self.scripts = {i: list(s) for i, s in scripts.items()}
        self.submitted, self.cancelled, self.in_flight, self.most = [], [], set(), 0

    def submit(self, spec):
        self.submitted.append((spec.index, spec.attempt))
        self.in_flight.add(spec.index)
        self.most = max(self.most, len(self.in_flight))
        return spec.index

    def poll(self, index):
        step = self.scripts[index].pop(0)
        if step == "!":
            raise KeyboardInterrupt
        if step != "r":
            self.in_flight.discard(index)
        return {"r": (base.RUNNING, None), "d": (base.DONE, {"job": index}),
                "f": (base.FAILED, f"job {index} broke\nmore")}[step]

    def cancel(self, index):
        self.cancelled.append(index)


def _specs(n):
    return [JobSpec(index=i, jobs=n, dataset="d", out="o", config={}, command="c") for i in range(n)]


def test_the_loop_retries_caps_concurrency_and_reports_what_kept_failing():
    engine = _Engine({0: "rd", 1: "f" + "rrd", 2: "ff", 3: "d"})
    results, failures, attempts = base.run_jobs(engine, _specs(4), retries=1, limit=2, plan=_Plan(),
                                                poll_s=0)
    assert engine.most <= 2  # at most `jobs` (here 2) in flight: submitit local starts all it gets
    assert set(results) == {0, 1, 3} and set(failures) == {2} and "job 2 broke" in failures[2]
    assert attempts == Counter({1: 1, 2: 2})
    assert (1, 1) in engine.submitted and (2, 1) in engine.submitted  # retries, as attempt 2


def test_a_job_that_returns_without_its_cells_is_a_failure():
    plan = _Plan()
    plan.missing_cells = {0: ["s0-vinn-byol-d1"]}
    results, failures, _ = base.run_jobs(_Engine({0: "dd"}), _specs(1), retries=1, limit=1,
                                         plan=plan, poll_s=0)
    assert not results and "ended without error but 1 cell of its shard are not on disk" in failures[0]


def test_an_interrupt_cancels_every_submitted_job():
    engine = _Engine({0: "r!", 1: "rr", 2: "r"})
    with pytest.raises(KeyboardInterrupt):
        base.run_jobs(engine, _specs(3), retries=1, limit=3, plan=_Plan(), poll_s=0)
    assert sorted(engine.cancelled) == [0, 1, 2]


# -- SLURM: the sbatch script submitit writes ---------------------------------------------------
def test_the_slurm_settings_reach_the_sbatch_script(tmp_path, monkeypatch):
    pytest.importorskip("submitit")
    from holodex_cli.ablation.executors.submitit_exec import SubmititEngine

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, body in {"srun": "exit 0", "scancel": "exit 0", "sacct": "exit 0",
                       "sbatch": 'cp "$1" "%s"; echo "Submitted batch job 4242"' % (tmp_path / "job.sh")}.items():
        (bin_dir / name).write_text(f"#!/bin/sh\n{body}\n")
        (bin_dir / name).chmod((bin_dir / name).stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    cfg = ExecutorConfig.from_options(executor="submitit", jobs=8, job_cpus=8, job_gpus=1,
                                      submitit_cluster="slurm", slurm_partition="gpu",
                                      slurm_time="2:00:00", slurm_mem="64G",
                                      slurm_param=["account=lab", "qos=high"])
    engine = SubmititEngine(cfg, tmp_path / "logs" / "submitit")
    assert engine.cluster == "slurm" and engine.threads == 8
    job = engine.submit(dataclasses.replace(_specs(8)[3], out=str(tmp_path)))
    assert job.job_id == "4242"
    script = (tmp_path / "job.sh").read_text()
    for line in ("#SBATCH --partition=gpu", "#SBATCH --time=120", "#SBATCH --mem=64G",
                 "#SBATCH --gpus-per-node=1", "#SBATCH --cpus-per-task=8", "#SBATCH --nodes=1",
                 "#SBATCH --account=lab", "#SBATCH --qos=high", "export OMP_NUM_THREADS=8"):
        assert line in script, (line, script)


def test_the_manifest_fields_are_the_runners(sweep_dataset, tmp_path, capsys):
    """The parent writes the manifest before any job (base.manifest_fields mirrors runner.run_sweep):
    the keys must stay the same, plus the executor settings."""
    code, _, err = run(capsys, "ablate", sweep_dataset, "--out", tmp_path / "local", *TINY,
                       "--policies", "vinn", "--demos", "all")
    assert code == 0, err
    from holodex_cli.ablation import SweepConfig

    local = json.loads((tmp_path / "local" / "manifest.json").read_text())
    cfg = SweepConfig.from_dict(local["config"])
    plan = base.plan_sweep(sweep_dataset, tmp_path / "jobs", cfg, ExecutorConfig("ray", jobs=2),
                           overwrite=False, command="holodex ablate")
    ours = plan.store.manifest
    assert set(ours) == set(local) | {"executor"}
    assert {k: v for k, v in ours.items() if k not in ("provenance", "executor")} == \
        {k: v for k, v in local.items() if k != "provenance"}
    assert ours["executor"]["executor"] == "ray" and ours["executor"]["jobs"] == 2
