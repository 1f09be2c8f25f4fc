"""``holodex quickstart``: the whole pipeline on the bundled ``data_samples/``, in minutes.

ingest -> train an encoder (small and quick) -> build the index -> export the policy ->
offline evaluation (held-out action MSE beside the mean-action predictor and a random-init
encoder) -> closed-loop sim evaluation when the sim extra is installed -> report.

The encoder training, offline and closed-loop evaluation run as a one-algorithm sweep (the
ablation stage's protocol, so the report reads like the full study's), and the encoder it
trained is indexed and exported as the deployable policy. Output directory::

    OUT/dataset  OUT/sweep (encoder in sweep/encoders/)  OUT/index  OUT/policy  OUT/report
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.errors import InputError, OutputExistsError
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)
DATA_DIR = "data_samples"


@dataclass
class QuickstartConfig:
    """Small settings that still learn something on data_samples/ within a few minutes on a CPU."""

    data: str | None = None  # recordings (default: the repository's data_samples/)
    algo: str = "byol"
    backbone: str = "small-spatial"  # train-encoder's CPU default
    image_size: int = 64
    camera: str | None = None  # default: every camera of the dataset (as train-encoder)
    encoder_steps: int = 300
    encoder_batch_size: int = 32
    head_dim: int | None = 512  # SSL projector/predictor width (None: the paper's 4096+)
    # the encoder's augmentation preset: train-encoder's default is "holodex" (no crop); the
    # bundled demos are spin, where the crop lifts VINN (bench/quickstart_augment.py, README)
    augment: str = "vinn"
    policies: list[str] = field(default_factory=lambda: ["vinn", "bc-rep", "bc"])
    demos: list[int | str] = field(default_factory=lambda: ["all"])
    k: list[int] = field(default_factory=lambda: [1, 3, 5, 10])
    bc_steps: int = 150
    sim_episodes: int = 20  # per policy and object set (0: no closed-loop scores)
    seed: int = 0
    device: str = "cpu"

    def sweep_config(self, cameras: list[str]) -> Any:
        """The ablation sweep that trains and scores the quickstart's encoder and policies."""
        from holodex_cli.ablation import SweepConfig
        from holodex_cli.ablation.config import head_options

        return SweepConfig(algos=[self.algo],
                           method_options=head_options([self.algo], self.head_dim) if self.head_dim else {},
                           policies=list(self.policies), demos=list(self.demos), seeds=1, seed=self.seed,
                           k=list(self.k), backbone=self.backbone, image_size=self.image_size,
                           encoder_steps=self.encoder_steps, encoder_batch_size=self.encoder_batch_size,
                           bc_steps=self.bc_steps, sim_episodes=self.sim_episodes, cameras=list(cameras),
                           encoder_options={"augment": self.augment}, device=self.device)

    def validate(self) -> "QuickstartConfig":
        """Its settings become a sweep's: that config's checks, before any work is done."""
        self.sweep_config([self.camera] if self.camera else []).validate()
        return self


def _has_recordings(d: Path) -> bool:
    return any(p.suffix in (".mcap", ".bag", ".db3") or (p / "metadata.yaml").is_file()
               for p in d.iterdir())


def _recordings_dir(d: Path) -> Path | None:
    """``d`` when it holds recordings, else its first sub-folder that does (data_samples/x/)."""
    if _has_recordings(d):
        return d
    subs = sorted(p for p in d.iterdir() if p.is_dir() and _has_recordings(p))
    if len(subs) > 1:
        log.info("%s has several recording sets; using %s", d, subs[0].name)
    return subs[0] if subs else None


def find_data_samples(data: str | Path | None = None) -> Path:
    """Recordings in ``data``, else in ``data_samples/`` (current directory or the repository)."""
    import holodex_cli

    if data is not None:
        p = Path(data)
        if not p.is_dir():
            raise InputError("no such recordings directory", path=p)
        found = _recordings_dir(p)
        if found is None:
            raise InputError("no recordings here (.mcap, .bag, .db3 or rosbag2 folders), nor in "
                             "its sub-folders", path=p)
        return found
    candidates = [Path.cwd() / DATA_DIR, Path(holodex_cli.__file__).resolve().parents[1] / DATA_DIR]
    for p in candidates:
        found = _recordings_dir(p) if p.is_dir() else None
        if found is not None:
            return found
    raise InputError(f"no {DATA_DIR}/ with recordings found (looked in "
                     f"{', '.join(str(c) for c in candidates)}); pass `data` DIR, or regenerate the "
                     f"samples with data_samples/regenerate.sh")


def _prepare_out(out: Path, overwrite: bool) -> None:
    if out.exists():
        if not overwrite:
            raise OutputExistsError(out)
        shutil.rmtree(out)
    out.mkdir(parents=True)


def _headline(cells: list[dict[str, Any]], algo: str, largest: int) -> dict[str, Any]:
    def get(policy: str, a: str) -> dict[str, Any] | None:
        return next((c for c in cells if c["policy"] == policy and c["algo"] == a
                     and c["demos"] in (largest, 0)), None)

    out: dict[str, Any] = {"demos": largest}
    for key, (policy, a) in {"vinn": ("vinn", algo), "bc_rep": ("bc-rep", algo),
                             "bc": ("bc", "scratch"), "random_init": ("vinn", "random"),
                             "mean_action": ("mean", "none"), "teacher": ("teacher", "none"),
                             "random_actions": ("random-policy", "none"),
                             "replay": ("replay", "none"), "state_nn": ("state-nn", "none")}.items():
        c = get(policy, a)
        if c is None:
            continue
        entry: dict[str, Any] = {"mse": c["mse"]}
        for objects, r in (c.get("sim") or {}).items():
            if isinstance(r, dict):
                entry[f"success_{objects}"] = f"{r['successes']}/{r['episodes']}"
        out[key] = entry
    return out


def run_quickstart(out: str | Path, config: QuickstartConfig | None = None, *,
                   overwrite: bool = False, progress: ProgressFactory = null_progress
                   ) -> dict[str, Any]:
    """Run the whole pipeline into ``out``; returns where everything is and the headline figures."""
    from holodex_cli.ablation import run_sweep
    from holodex_cli.ablation.store import load_sweep
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.io.ingest import IngestConfig, ingest
    from holodex_cli.knn.build import build_index
    from holodex_cli.knn.export import export_policy
    from holodex_cli.knn.index_store import IndexConfig
    from holodex_cli.reporting.report import build_report
    from holodex_cli.runtime import Policy

    cfg = (dataclasses.replace(config) if config is not None else QuickstartConfig()).validate()
    data = find_data_samples(cfg.data)
    out = Path(out)
    _prepare_out(out, overwrite)
    timings: dict[str, float] = {}
    t = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        timings[name] = round(now - t, 2)
        t = now

    ingest([data], out / "dataset", IngestConfig(), progress=progress)
    dataset = Dataset.open(out / "dataset")
    cameras = [cfg.camera] if cfg.camera else list(dataset.cameras)
    lap("ingest")

    sweep = run_sweep(out / "dataset", out / "sweep", cfg.sweep_config(cameras), progress=progress)
    lap("train_and_evaluate")

    results = load_sweep([out / "sweep"])
    split = results.manifest["splits"][str(cfg.seed)]
    encoder = out / "sweep" / "encoders" / f"{cfg.algo}-s{cfg.seed}"
    build_index(out / "dataset", encoder, out / "index",
                IndexConfig(cameras=cameras, episodes=sorted(split["train"])), progress=progress)
    k = results.manifest["protocol"]["policy_k"]
    export_policy(out / "index", out / "policy", {"k": k}, progress=progress)
    lap("index_and_export")

    # the exported bundle answers like the sweep's VINN policy: act on one held-out frame
    policy = Policy.load(out / "policy")
    row = int(dataset.rows(split["val"][:1])[0])
    action = policy.act({c: np.asarray(dataset.images(c)[row]) for c in cameras}, dataset.states[row])
    check = {"held_out_row": row, "action_norm": float(np.linalg.norm(action)),
             "nearest": policy.explain()[0] if policy.explain() else None}

    report = build_report([out / "sweep"], out / "report", progress=progress)
    lap("report")
    largest = max(int(c["demos"]) for c in results.cells)
    return {
        "out": str(out), "data": str(data), "dataset": str(out / "dataset"),
        "encoder": str(encoder), "index": str(out / "index"), "policy": str(out / "policy"),
        "sweep": str(out / "sweep"), "report": report["html"], "report_md": report["markdown"],
        "episodes": {"train": split["train"], "held_out": split["val"]},
        "sim": sweep["sim"], "headline": _headline(results.cells, cfg.algo, largest),
        "policy_check": check, "counters": sweep["counters"], "timings_s": timings,
        "wall_s": round(sum(timings.values()), 2), "config": dataclasses.asdict(cfg),
    }
