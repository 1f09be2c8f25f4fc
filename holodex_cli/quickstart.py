"""``holodex quickstart``: the whole pipeline on the bundled ``data_samples/``, in minutes.

ingest -> train an encoder (small and quick) -> build the index -> export the policy ->
offline evaluation (held-out action MSE beside the mean-action predictor and a random-init
encoder) -> closed-loop sim evaluation when the sim extra is installed -> report.

The encoder training, offline and closed-loop evaluation run as a one-algorithm sweep (the
ablation stage's protocol, so the report reads like the full study's), and the encoder it
trained is indexed and exported as the deployable policy. Output directory::

    OUT/dataset  OUT/sweep (encoder in sweep/encoders/)  OUT/index  OUT/policy  OUT/report
    OUT/quickstart.json  (the settings it was started with)

Each stage's output is written atomically, so an interrupted run leaves only finished stages
(and the sweep's finished cells); a run into the same OUT with the same settings picks up from
there (``finished_stages`` says what is done), and other settings are refused. An interrupt
before the dataset was written removes OUT again.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.errors import InputError, OutputExistsError, UsageError
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)
DATA_DIR = "data_samples"
STATE_FILE = "quickstart.json"  # OUT/quickstart.json: the settings a quickstart was started with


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


def _settings(cfg: QuickstartConfig) -> dict[str, Any]:
    """The settings as saved in OUT/quickstart.json (JSON types; ``data`` an absolute path)."""
    data = str(Path(cfg.data).resolve()) if cfg.data is not None else None
    return json.loads(json.dumps(dataclasses.asdict(dataclasses.replace(cfg, data=data))))


def saved_config(out: str | Path) -> QuickstartConfig | None:
    """The settings the quickstart in ``out`` was started with; None where ``out`` holds none."""
    path = Path(out) / STATE_FILE
    if not path.is_file():
        return None
    try:
        state = json.loads(path.read_text())
        return QuickstartConfig(**state["config"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"unreadable quickstart settings ({e}); pass `overwrite` to start the "
                         f"quickstart again", path=path) from None


def check_resume(out: str | Path, config: QuickstartConfig) -> list[str] | None:
    """For a run into an existing ``out``: what its quickstart has finished (``finished_stages``),
    or None where ``out`` does not exist or is empty. Refused: an ``out`` that holds something
    else (exit 4), or a quickstart started with other settings (one line naming each)."""
    out = Path(out)
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return None
    saved = saved_config(out) if out.is_dir() else None
    if saved is None:
        raise OutputExistsError(out, f"already exists and holds no quickstart to continue (no "
                                     f"{STATE_FILE}); pass `overwrite` to replace it, or choose "
                                     f"another `out`")
    then, now = _settings(saved), _settings(config)
    changed = [f"`{k}` {json.dumps(then.get(k))} -> {json.dumps(now.get(k))}"
               for k in now if then.get(k) != now.get(k)]
    if changed:
        raise UsageError(f"this quickstart was started with other settings ({', '.join(changed)}); "
                         f"give the same ones to continue it (`resume` takes the saved ones), "
                         f"`overwrite` to start again, or choose another `out`", path=out)
    return finished_stages(out, config)["done"]


def finished_stages(out: str | Path, config: QuickstartConfig | None = None) -> dict[str, Any]:
    """What the quickstart in ``out`` has finished and what is left, as phrases in pipeline order:
    ``{"done": [...], "left": [...], "cells": N}`` (``config``: default the saved settings)."""
    from holodex_cli.ablation.store import RESULTS
    from holodex_cli.manifests import MANIFEST
    from holodex_cli.models.checkpoint import checkpoint_dir, list_checkpoints

    out = Path(out)
    cfg = config or saved_config(out) or QuickstartConfig()
    sweep = out / "sweep"
    encoder = sweep / "encoders" / f"{cfg.algo}-s{cfg.seed}"
    cells = len(list((sweep / "cells").glob("*.json"))) if (sweep / "cells").is_dir() else 0
    done, left = [], []
    (done if (out / "dataset" / MANIFEST).is_file() else left).append("the dataset")
    if (encoder / MANIFEST).is_file():
        done.append("the encoder")
    else:
        ckpts = list_checkpoints(checkpoint_dir(encoder))
        if ckpts:
            done.append(f"an encoder checkpoint at step {int(ckpts[-1].stem.split('_')[1])}")
        left.append("the encoder")
    swept = (sweep / RESULTS).is_file()
    if cells:
        done.append(f"{cells} sweep cell{'s' if cells != 1 else ''}" + ("" if swept else " (of the grid)"))
    if not swept:
        left.append("the rest of the sweep's cells" if cells else "the sweep's cells")
    for name, sub in (("the index", "index"), ("the policy bundle", "policy"), ("the report", "report")):
        (done if (out / sub / MANIFEST).is_file() else left).append(name)
    return {"done": done, "left": left, "cells": cells}


def _prepare_out(out: Path, cfg: QuickstartConfig, overwrite: bool) -> list[str] | None:
    """A new ``out`` (its settings saved), or the stages done in the one to continue."""
    if out.exists() and overwrite:
        shutil.rmtree(out)
    done = check_resume(out, cfg)
    if done is not None:
        return done
    out.mkdir(parents=True, exist_ok=True)
    from holodex_cli.manifests import write_json

    write_json(out / STATE_FILE, {"kind": "quickstart", "config": _settings(cfg)})
    return None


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
        if c.get("one_second"):  # VINN's 1 s action error with its chance levels (metrics)
            entry["one_second"] = {k: c["one_second"][k] for k in ("nearest", "random_pick",
                                                                   "mean_action")}
        for objects, r in (c.get("sim") or {}).items():
            if isinstance(r, dict):
                entry[f"success_{objects}"] = f"{r['successes']}/{r['episodes']}"
        out[key] = entry
    return out


def run_quickstart(out: str | Path, config: QuickstartConfig | None = None, *,
                   overwrite: bool = False, progress: ProgressFactory = null_progress
                   ) -> dict[str, Any]:
    """Run the whole pipeline into ``out``; returns where everything is and the headline figures.

    An ``out`` holding a quickstart started with the same settings is continued: its finished
    stages are kept (``resumed`` lists them); other settings are refused (UsageError)."""
    from holodex_cli.artifacts import output_lock

    cfg = (dataclasses.replace(config) if config is not None else QuickstartConfig()).validate()
    data = find_data_samples(cfg.data)
    out = Path(out)
    with output_lock(out):  # a second quickstart into the same OUT fails fast (exit 4)
        done_before = _prepare_out(out, cfg, overwrite)
        if done_before:
            log.info("continuing the quickstart in %s: %s done before", out, ", ".join(done_before))
        try:
            summary = _run_stages(out, cfg, data, progress)
        except KeyboardInterrupt:
            if not finished_stages(out, cfg)["done"]:
                shutil.rmtree(out, ignore_errors=True)  # nothing finished: leave no OUT behind
            raise
    summary["resumed"] = done_before or []
    return summary


def _run_stages(out: Path, cfg: QuickstartConfig, data: Path, progress: ProgressFactory
                ) -> dict[str, Any]:
    """Each stage not finished yet (a stage's output is atomic: there means finished)."""
    from holodex_cli.ablation import run_sweep
    from holodex_cli.ablation.store import load_sweep
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.io.ingest import IngestConfig, ingest
    from holodex_cli.knn.build import build_index
    from holodex_cli.knn.export import export_policy
    from holodex_cli.knn.index_store import IndexConfig
    from holodex_cli.manifests import MANIFEST
    from holodex_cli.reporting.report import build_report
    from holodex_cli.reporting.verdict import verdict
    from holodex_cli.runtime import Policy

    timings: dict[str, float] = {}
    skipped: list[str] = []
    t = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        timings[name] = round(now - t, 2)
        t = now

    def finished(sub: str) -> bool:
        if (out / sub / MANIFEST).is_file():
            skipped.append(sub)
            return True
        return False

    if not finished("dataset"):
        ingest([data], out / "dataset", IngestConfig(), progress=progress)
    dataset = Dataset.open(out / "dataset")
    cameras = [cfg.camera] if cfg.camera else list(dataset.cameras)
    lap("ingest")

    # the sweep resumes itself: its trained encoder and finished cells are kept on disk
    sweep = run_sweep(out / "dataset", out / "sweep", cfg.sweep_config(cameras), progress=progress)
    lap("train_and_evaluate")

    results = load_sweep([out / "sweep"])
    split = results.manifest["splits"][str(cfg.seed)]
    encoder = out / "sweep" / "encoders" / f"{cfg.algo}-s{cfg.seed}"
    if not finished("index"):
        build_index(out / "dataset", encoder, out / "index",
                    IndexConfig(cameras=cameras, episodes=sorted(split["train"])), progress=progress)
    k = results.manifest["protocol"]["policy_k"]
    if not finished("policy"):
        export_policy(out / "index", out / "policy", {"k": k}, progress=progress)
    lap("index_and_export")

    # the exported bundle answers like the sweep's VINN policy: act on one held-out frame
    policy = Policy.load(out / "policy")
    row = int(dataset.rows(split["val"][:1])[0])
    action = policy.act({c: np.asarray(dataset.images(c)[row]) for c in cameras}, dataset.states[row])
    check = {"held_out_row": row, "action_norm": float(np.linalg.norm(action)),
             "nearest": policy.explain()[0] if policy.explain() else None}

    if finished("report"):
        report = {"html": str(out / "report" / "report.html"),
                  "markdown": str(out / "report" / "report.md")}
    else:
        report = build_report([out / "sweep"], out / "report", progress=progress)
    lap("report")
    largest = max(int(c["demos"]) for c in results.cells)
    return {
        "out": str(out), "data": str(data), "dataset": str(out / "dataset"),
        "encoder": str(encoder), "index": str(out / "index"), "policy": str(out / "policy"),
        "sweep": str(out / "sweep"), "report": report["html"], "report_md": report["markdown"],
        "episodes": {"train": split["train"], "held_out": split["val"]},
        "sim": sweep["sim"], "headline": _headline(results.cells, cfg.algo, largest),
        "verdict": verdict(results.cells),
        "policy_check": check, "counters": sweep["counters"], "timings_s": timings,
        "wall_s": round(sum(timings.values()), 2), "config": dataclasses.asdict(cfg),
        "skipped": skipped,
    }
