"""``holodex report``: one or more sweep directories -> tables, figures, report.md, report.html.

Report directory::

    manifest.json     kind "report": the sweeps it was made from, provenance
    report.html       self-contained (figures embedded as base64)
    report.md         Markdown (figures linked from figures/)
    tables/*.csv      every table in long form (one number per row)
    figures/*.png
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from holodex_cli.ablation.store import SweepResults, load_sweep
from holodex_cli.artefact_kinds import REPORT
from holodex_cli.artifacts import atomic_directory, check_new_output, provenance
from holodex_cli.errors import InputError
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.reporting import plots
from holodex_cli.reporting.failure_table import failure_table
from holodex_cli.reporting.render import Section, to_html, to_markdown
from holodex_cli.reporting.retrieval_table import retrieval_table
from holodex_cli.reporting.verdict import verdict
from holodex_cli.reporting.tables import (ALGO_NAMES, Table, mse_table, mse_vs_k_table,
                                          one_second_table,
                                          success_table)

log = logging.getLogger(__name__)
TABLE_FILES = {"success": "success.csv", "mse": "mse.csv", "mse_vs_k": "mse_vs_k.csv",
               "retrieval": "retrieval.csv", "failures": "failures.csv",
               "one_second": "one_second.csv"}


def build_tables(results: SweepResults) -> dict[str, Table]:
    cells = results.cells
    k = (results.manifest.get("protocol") or {}).get("policy_k")
    tables = {"mse": mse_table(cells, k)}
    succ = success_table(cells)
    if succ is not None:
        tables = {"success": succ, **tables}
    one_second = one_second_table(cells)
    if one_second is not None:
        tables["one_second"] = one_second
    if not nearest_only(results):  # under `nearest` every k scores the same: no table
        by_k = mse_vs_k_table(cells)
        if by_k is not None:
            tables["mse_vs_k"] = by_k
    retrieval = retrieval_table(cells)
    if retrieval is not None:
        tables["retrieval"] = retrieval
    failures = failure_table(cells)
    if failures is not None:
        tables["failures"] = failures
    return tables


def nearest_only(results: SweepResults) -> bool:
    """The sweep's VINN acts on its nearest frame alone (``nearest`` weighting), so k changes
    no figure and an error-vs-k table or plot would carry no information."""
    return ((results.manifest.get("config") or {}).get("weighting")) == "nearest"


def _offline_text(results: SweepResults, tables: dict[str, Table]) -> list[str]:
    """Why VINN's 1-step error can sit above the mean action's while it is the policy that
    works in closed loop, and which offline figure to choose by instead."""
    text = [
        "Read the 1-step figure with care: a single nearest frame's action carries the whole "
        "spread of one demonstration sample, so its z-scored MSE sits near a random demo frame's "
        "(about the mean action's + 1.0), above the mean action's, even when the retrieval is "
        "right; an averaging predictor (BC) can score below the mean action and still never "
        "succeed in closed loop. Compare VINN with a random demo frame, not the mean action.",
    ]
    if "one_second" in tables:
        text.append("The 1 s action error (the nearest frame's action over one second against "
                    "the held-out frame's) is the offline figure that follows closed-loop success "
                    "in the rig (bench/offline_vs_closed_loop.py): choose encoders by it on real "
                    "data, where there is no sim.")
    if nearest_only(results):
        text.append("The error-vs-k table is left out: under the `nearest` weighting only the "
                    "nearest frame acts, so every k scores the same.")
    return text


def _setup_items(results: SweepResults) -> list[str]:
    m = results.manifest
    cfg = m.get("config") or {}
    ds = m.get("dataset") or {}
    sizes = ", ".join(s["label"] if s["label"] == "all" else str(s["demos"]) for s in m.get("sizes", []))
    seeds = sorted({int(c["seed"]) for c in results.cells})
    items = [
        f"dataset: {ds.get('path')} ({ds.get('num_episodes')} episodes, {ds.get('num_frames')} frames)",
        f"encoders: {', '.join(ALGO_NAMES.get(a, a) for a in cfg.get('algos', []))} "
        f"({cfg.get('backbone')}, {cfg.get('image_size')} px, "
        + (f"{cfg.get('encoder_epochs')} epochs" if cfg.get("encoder_epochs")
           else f"{cfg.get('encoder_steps')} steps") + ")",
        f"policies: {', '.join(cfg.get('policies', []))}; VINN k values {cfg.get('k')}, "
        f"headline k = {(m.get('protocol') or {}).get('policy_k')}, {cfg.get('weighting')} weighting; "
        f"offline prediction: "
        + ("neighbours' own actions s[t*+k] - s[t*]" if cfg.get("offline_mode", "relative") == "relative"
           else "s[t*+k] - s_t") + f"; sim policy mode {cfg.get('sim_mode', 'current')}",
        f"dataset sizes (demos): {sizes}; seeds: {', '.join(map(str, seeds))}; "
        f"{cfg.get('val_episodes')} held-out episodes per seed",
        f"cells: {len(results.cells)}; sweep: {', '.join(str(p) for p in results.paths)}",
        f"sim: {(m.get('sim') or {}).get('note', 'n/a')}",
    ]
    return items


def _strips(results: SweepResults, fig_dir: Path) -> list[tuple[Path, str]]:
    out = []
    cells = [c for c in results.cells if c.get("neighbours")]
    cells.sort(key=lambda c: (c["algo"] == "random", c["algo"]))
    for c in cells:
        src = results.file(c["neighbours"])
        if src is None:
            log.warning("neighbour strip %s is missing; skipped", c["neighbours"])
            continue
        with np.load(src) as z:
            strip = {k: z[k] for k in z.files}
        name = ALGO_NAMES.get(c["algo"], c["algo"])
        title = (f"VINN ({name}), seed {c['seed']}, {c['demos']} demos: held-out frames and their "
                 f"nearest demo frames")
        path = plots.neighbour_strip(strip, title, fig_dir / f"neighbours_{c['algo']}.png")
        out.append((path, title))
    return out


def _protocol_text(results: SweepResults) -> list[str]:
    return [
        "Per seed the episodes are split once: held-out episodes never reach an encoder or a "
        "BC head. One encoder per algorithm and seed is trained on all training episodes; each "
        "dataset size is a seeded random subset of the training episodes (nested across sizes) "
        "that forms the VINN database and the BC training set.",
        "Action MSE is measured on every held-out frame against s_{t+k} - s_t, z-scored per joint "
        "with the standard deviation of the seed's training actions, so numbers are comparable "
        "across methods and sizes (the mean-action predictor scores about 1.0 when held-out "
        "actions are spread like the training ones); the random-init encoder is the floor a "
        "trained representation must beat.",
    ]


def build_report(sweeps: Iterable[str | Path], out: str | Path, *, overwrite: bool = False,
                 progress: ProgressFactory = null_progress, command: str | None = None
                 ) -> dict[str, Any]:
    """Write the report directory; returns paths and the tables (for the terminal)."""
    sweeps = [Path(p) for p in sweeps]
    check_new_output(out, overwrite)  # before loading and tabling the sweep
    results = load_sweep(sweeps)
    if not results.cells:
        raise InputError("the sweep has no finished cells yet; run holodex ablate first",
                         path=sweeps[0])
    tables = build_tables(results)
    with progress("report", total=6, unit="step") as task, \
            atomic_directory(out, overwrite) as tmp:
        (tmp / "tables").mkdir()
        fig_dir = tmp / "figures"
        fig_dir.mkdir()
        for name, t in tables.items():
            (tmp / "tables" / TABLE_FILES[name]).write_text(t.to_csv())
        task.advance(1)
        fig = {"error_vs_demos": plots.error_vs_demos(results.cells, fig_dir)}
        task.advance(1)
        fig["success_vs_demos"] = plots.success_vs_demos(results.cells, fig_dir)
        if not nearest_only(results):
            fig["error_vs_k"] = plots.error_vs_k(results.cells, fig_dir)
        task.advance(1)
        fig["encoder_loss"] = plots.encoder_loss(results.curves, fig_dir)
        task.advance(1)
        strips = _strips(results, fig_dir)
        task.advance(1)

        def figs(*pairs: tuple[str, str]) -> list[tuple[Path, str]]:
            return [(fig[k], cap) for k, cap in pairs if fig.get(k) is not None]

        sections = [Section("Verdict", text=[verdict(results.cells)]),
                    Section("Setup", items=_setup_items(results), text=_protocol_text(results))]
        if "success" in tables:
            sections.append(Section("Closed-loop success", tables=[tables["success"]], figures=figs(
                ("success_vs_demos", "Success rate vs number of demos (Wilson 95% intervals)"))))
        if "failures" in tables:
            sections.append(Section("How episodes failed", tables=[tables["failures"]], text=[
                "Why each closed-loop episode that did not succeed ended: an object dropped off "
                "the hand, tipped over on it, turned past the goal, or the time limit reached "
                "with the task unfinished (short of the goal, or not held there)."]))
        offline = [tables["mse"]] + ([tables["one_second"]] if "one_second" in tables else [])
        sections.append(Section("Offline action error", tables=offline, text=_offline_text(results, tables),
                                figures=figs(
            ("error_vs_demos", "Held-out action MSE vs number of demos, per algorithm "
                               "(mean ± std over seeds)"))))
        if "retrieval" in tables:
            sections.append(Section("Retrieval quality", tables=[tables["retrieval"]], text=[
                "In closed loop, how far the demo frame each VINN policy acted on was from the "
                "live episode in the object's privileged pose (never given to a policy), next to "
                "the best frame its database held: the gap is the encoder's, not the data's."]))
        if "mse_vs_k" in tables:
            sections.append(Section("Number of neighbours", tables=[tables["mse_vs_k"]],
                                    figures=figs(("error_vs_k", "VINN error vs k"))))
        if fig.get("encoder_loss") is not None:
            sections.append(Section("Encoder training", figures=figs(
                ("encoder_loss", "Self-supervised loss per encoder and seed"))))
        if strips:
            sections.append(Section("What the policy matches", figures=strips, text=[
                "Each row: a held-out frame (left) and the demo frames VINN retrieved for it, "
                "nearest first, with their episode, frame and embedding distance."]))
        title = "holodex ablation report"
        (tmp / "report.md").write_text(to_markdown(title, sections, tmp))
        (tmp / "report.html").write_text(to_html(title, sections))
        figures = sorted(p.relative_to(tmp).as_posix() for p in fig_dir.glob("*.png"))
        REPORT.write_manifest(tmp, sweeps=[str(p.resolve()) for p in sweeps],
                              protocol_fingerprint=results.manifest.get("protocol_fingerprint"),
                              cells=len(results.cells), tables=sorted(TABLE_FILES[n] for n in tables),
                              figures=figures,
                              provenance=provenance(command, {f"sweep_{i}": p for i, p in enumerate(sweeps)}))
        task.advance(1)
    out = Path(out)
    return {"report": str(out), "html": str(out / "report.html"), "markdown": str(out / "report.md"),
            "tables_csv": {n: str(out / "tables" / TABLE_FILES[n]) for n in tables},
            "figures": [str(out / f) for f in figures], "cells": len(results.cells),
            "verdict": sections[0].text[0],
            "tables": [dataclasses.asdict(t) for t in tables.values()]}
