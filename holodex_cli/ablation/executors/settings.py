"""Where a sweep's jobs run: the executor's settings (saved in the sweep's manifest), checked.

Field names are ``holodex ablate``'s option names (``slurm_partition`` is ``--slurm-partition``),
so a message naming a field in backticks reads as the flag on the command line.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from typing import Any, Iterable

from holodex_cli.errors import UsageError
from holodex_cli.extras import install_hint

EXECUTORS = ("local", "submitit", "ray")
SUBMITIT_CLUSTERS = ("auto", "slurm", "local")
# one line where the extra is missing (as the other extras': extras.install_hint)
MISSING_EXTRA = "the {executor} executor needs {module}: " + install_hint("cluster")
SLURM_DEFAULT_TIME_MIN = 24 * 60  # submitit's own default is 5 minutes: every real cell is longer
# submitit's local executor kills a job after 2 minutes unless told otherwise: a week instead
LOCAL_TIMEOUT_MIN = 7 * 24 * 60
_MEM = re.compile(r"^[1-9][0-9]*[KMGT]?$", re.IGNORECASE)


@dataclass
class ExecutorConfig:
    """How ``holodex ablate`` runs a sweep: in this process (``local``) or as ``jobs`` jobs, job
    i of n running shard i/n of the sweep's groups into the same sweep directory."""

    executor: str = "local"
    jobs: int = 1
    retries: int = 1  # a failed job is submitted again this many times (it resumes)
    job_cpus: int | None = None  # CPUs (torch/FAISS threads) per job; default: an equal share
    job_gpus: int = 0
    submitit_cluster: str = "auto"  # auto: SLURM where sbatch/srun exist, else local processes
    slurm_partition: str | None = None
    slurm_time: str | None = None  # sbatch's --time: minutes, HH:MM:SS, D-HH:MM, ...
    slurm_mem: str | None = None  # sbatch's --mem, e.g. 32G
    slurm_param: dict[str, Any] = field(default_factory=dict)  # more #SBATCH lines
    ray_address: str | None = None  # None: start a local Ray for this sweep

    @classmethod
    def from_options(cls, *, slurm_param: Iterable[str] | dict | None = None,
                     **values: Any) -> "ExecutorConfig":
        """From the command line's values (``slurm_param`` as KEY=VALUE strings), checked."""
        params = slurm_param if isinstance(slurm_param, dict) else parse_slurm_params(slurm_param)
        return cls(slurm_param=params, **values).validate()

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> "ExecutorConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in (d or {}).items() if k in names})

    @property
    def distributed(self) -> bool:
        return self.executor != "local"

    def record(self) -> dict[str, Any]:
        """What the sweep's manifest keeps (``executor``)."""
        return dataclasses.asdict(self)

    def validate(self, device: str | None = None) -> "ExecutorConfig":
        if self.executor not in EXECUTORS:
            raise UsageError(f"unknown executor {self.executor!r} in `executor`; choose from "
                             f"{', '.join(EXECUTORS)}")
        if self.jobs < 1:
            raise UsageError(f"`jobs` must be >= 1, got {self.jobs}")
        if self.retries < 0:
            raise UsageError(f"`retries` must be >= 0, got {self.retries}")
        if self.job_cpus is not None and self.job_cpus < 1:
            raise UsageError(f"`job_cpus` must be >= 1, got {self.job_cpus}")
        if self.job_gpus < 0:
            raise UsageError(f"`job_gpus` must be >= 0, got {self.job_gpus}")
        if self.submitit_cluster not in SUBMITIT_CLUSTERS:
            raise UsageError(f"`submitit_cluster` must be one of {', '.join(SUBMITIT_CLUSTERS)}, "
                             f"got {self.submitit_cluster!r}")
        if self.executor == "local" and self.jobs > 1:
            raise UsageError(f"`jobs` {self.jobs} needs `executor` submitit or ray (local runs "
                             f"the sweep in this process; `executor` ray with `jobs` {self.jobs} "
                             f"runs it as {self.jobs} processes on this machine)")
        slurm = {"slurm_partition": self.slurm_partition, "slurm_time": self.slurm_time,
                 "slurm_mem": self.slurm_mem, "slurm_param": self.slurm_param or None}
        given = [name for name, v in slurm.items() if v is not None]
        if given and self.executor != "submitit":
            raise UsageError(f"`{given[0]}` is a setting of `executor` submitit (SLURM), not of "
                             f"{self.executor}")
        if self.ray_address is not None and self.executor != "ray":
            raise UsageError(f"`ray_address` is a setting of `executor` ray, not of {self.executor}")
        if self.slurm_time is not None:
            slurm_minutes(self.slurm_time)
        if self.slurm_mem is not None and not _MEM.match(str(self.slurm_mem)):
            raise UsageError(f"`slurm_mem` must look like a SLURM memory size (MB, or with K, "
                             f"M, G or T: 32G), got {self.slurm_mem!r}")
        if device is not None and self.distributed and device == "cuda" and self.job_gpus < 1:
            # submitit hides the GPUs from a job that asks for none (CUDA_VISIBLE_DEVICES=""),
            # and Ray (2.61) no longer does: every job would land on GPU 0, unreserved
            raise UsageError(f"`device` cuda with `executor` {self.executor} needs `job_gpus` >= 1 "
                             f"(the GPUs each job reserves)")
        return self

    def time_limit_min(self, cluster: str) -> int:
        """The jobs' time limit, minutes (submitit's ``timeout_min``)."""
        if self.slurm_time is not None:
            return slurm_minutes(self.slurm_time)
        return SLURM_DEFAULT_TIME_MIN if cluster == "slurm" else LOCAL_TIMEOUT_MIN


def parse_slurm_params(items: Iterable[str] | None) -> dict[str, Any]:
    """``["account=lab", "qos=high", "exclusive"]`` -> {"account": "lab", "qos": "high",
    "exclusive": True}: more ``#SBATCH --KEY=VALUE`` lines (a bare KEY: a flag)."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = str(item).partition("=")
        key = key.strip().lstrip("-").replace("-", "_")
        if not key or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", key):
            raise UsageError(f"`slurm_param` {item!r} must look like KEY=VALUE (an sbatch option "
                             f"without its dashes, e.g. account=mylab)")
        out[key] = value.strip() if sep else True
    return out


def slurm_minutes(text: str | int) -> int:
    """sbatch's --time formats (minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS) -> whole
    minutes, rounded up."""
    s = str(text).strip()
    try:
        days, hms = (s.split("-", 1) if "-" in s else ("0", s))
        parts = [int(p) for p in hms.split(":")]
        d = int(days)
        if "-" in s:  # D-HH[:MM[:SS]]
            h, m, sec = (parts + [0, 0])[:3]
        elif len(parts) == 1:
            h, m, sec = 0, parts[0], 0
        elif len(parts) == 2:
            h, m, sec = 0, parts[0], parts[1]
        else:
            h, m, sec = parts[:3]
        if len(parts) > 3 or min(d, h, m, sec) < 0:
            raise ValueError
    except ValueError:
        raise UsageError(f"`slurm_time` must be minutes or sbatch's HH:MM:SS / D-HH:MM:SS, got "
                         f"{text!r}") from None
    seconds = ((d * 24 + h) * 60 + m) * 60 + sec
    if seconds <= 0:
        raise UsageError(f"`slurm_time` must be more than 0, got {text!r}")
    return -(-seconds // 60)


def machine_cpus() -> int:
    """CPUs this process may run on (its affinity: what SLURM or taskset gave it)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def cpu_share(config: ExecutorConfig, cpus: int) -> int:
    """Threads per job: ``job_cpus``, else an equal share of ``cpus`` (at least one)."""
    return int(config.job_cpus) if config.job_cpus else max(1, cpus // max(1, config.jobs))
