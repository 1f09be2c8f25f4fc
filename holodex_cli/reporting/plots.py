"""The report's figures (matplotlib, Agg, PNG); each function returns the files it wrote.

Figures are drawn on ``matplotlib.figure.Figure`` objects directly (no pyplot state), which
renders with the Agg backend whatever backend the user has configured.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.reporting.tables import ALGO_NAMES, ALGO_ORDER, mean_std, method_label, wilson

log = logging.getLogger(__name__)
DPI = 110
POLICY_TITLES = {"vinn": "VINN", "act": "ACT (LeRobot)", "diffusion": "Diffusion Policy (LeRobot)",
                 "bc-rep": "BC-Rep", "bc": "BC (end to end)"}


def _figure(ncols: int, width: float = 4.2, height: float = 3.4):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, axes


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, format="png")
    return path


def _series(cells: list[dict[str, Any]], policy: str, algo: str, value: str = "mse"
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    by: dict[int, list[float]] = defaultdict(list)
    for c in cells:
        if c["policy"] == policy and c["algo"] == algo and c.get(value) is not None:
            by[int(c["demos"])].append(float(c[value]))
    xs = np.array(sorted(by))
    stats = [mean_std(by[x]) for x in xs]
    return xs, np.array([m for m, _ in stats]), np.array([s for _, s in stats])


def _demo_axis(ax: Any, xs: list[int]) -> None:
    if xs and max(xs) / max(min(xs), 1) >= 5:
        from matplotlib.ticker import NullFormatter, NullLocator

        ax.set_xscale("log")
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(sorted(set(xs)))
    ax.set_xticklabels([str(x) for x in sorted(set(xs))])
    ax.set_xlabel("demos in the database / training set")
    ax.grid(alpha=0.3)


def _one_size(cells: list[dict[str, Any]]) -> bool:
    """Fewer than two dataset sizes: a curve over sizes would be one point per line, so the
    table says it all and no plot is drawn."""
    return len({int(c["demos"]) for c in cells if int(c["demos"]) > 0}) < 2


def error_vs_demos(cells: list[dict[str, Any]], out: Path) -> Path | None:
    cells = [c for c in cells if c.get("mse") is not None]  # the peers have no held-out error
    policies = [p for p in POLICY_TITLES if any(c["policy"] == p for c in cells)]
    if not policies or _one_size(cells):
        return None
    fig, axes = _figure(len(policies))
    xs_all = sorted({int(c["demos"]) for c in cells if int(c["demos"]) > 0})
    ref = {("vinn", "random"): dict(color="0.5", ls="--"), ("mean", "none"): dict(color="k", ls=":")}
    for ax, policy in zip(axes, policies):
        algos = sorted({c["algo"] for c in cells if c["policy"] == policy and c["algo"] != "random"},
                       key=lambda a: ALGO_ORDER.get(a, 9))
        for algo in algos:
            xs, m, s = _series(cells, policy, algo)
            ax.errorbar(xs, m, yerr=s, marker="o", capsize=3, label=method_label(policy, algo))
        for (p, a), style in ref.items():
            xs, m, s = _series(cells, p, a)
            if len(xs):
                ax.errorbar(xs, m, yerr=s, capsize=2, label=method_label(p, a), **style)
        ax.set_title(POLICY_TITLES[policy])
        ax.set_ylabel("held-out action MSE (z-scored)")
        _demo_axis(ax, xs_all)
        ax.legend(fontsize=7)
    return _save(fig, out / "error_vs_demos.png")


def success_vs_demos(cells: list[dict[str, Any]], out: Path) -> Path | None:
    sim_cells = [c for c in cells if c.get("sim")]
    policies = [p for p in POLICY_TITLES if any(c["policy"] == p for c in sim_cells)]
    if not policies or _one_size(sim_cells):
        return None
    fig, axes = _figure(len(policies))
    xs_all = sorted({int(c["demos"]) for c in sim_cells if int(c["demos"]) > 0})
    for ax, policy in zip(axes, policies):
        algos = sorted({c["algo"] for c in sim_cells if c["policy"] == policy},
                       key=lambda a: ALGO_ORDER.get(a, 9))
        for i, algo in enumerate(algos):
            color = f"C{i}"
            # the two object sets are drawn slightly apart so their intervals stay readable
            for objects, ls, dodge in (("train", "-", 0.97), ("unseen", "--", 1.03)):
                pooled: dict[int, list[int]] = defaultdict(lambda: [0, 0])
                for c in sim_cells:
                    r = c["sim"].get(objects)
                    if c["policy"] == policy and c["algo"] == algo and r:
                        pooled[int(c["demos"])][0] += int(r["successes"])
                        pooled[int(c["demos"])][1] += int(r["episodes"])
                if not pooled:
                    continue
                xs = sorted(pooled)
                rate = np.array([pooled[x][0] / pooled[x][1] for x in xs])
                lo_hi = np.array([wilson(*pooled[x]) for x in xs])
                yerr = np.stack([rate - lo_hi[:, 0], lo_hi[:, 1] - rate])
                ax.errorbar(np.array(xs) * dodge, rate, yerr=yerr, marker="o" if objects == "train"
                            else "s", capsize=3, color=color, ls=ls,
                            label=f"{method_label(policy, algo)}, {objects} objects")
        for ref, color in (("teacher", "0.3"), ("random-policy", "0.65"), ("replay", "tab:brown"),
                           ("state-nn", "tab:olive")):
            got = [c["sim"]["train"] for c in cells if c["policy"] == ref and c.get("sim")
                   and c["sim"].get("train")]
            if got:
                rate = sum(r["successes"] for r in got) / max(sum(r["episodes"] for r in got), 1)
                ax.axhline(rate, color=color, ls=":", label=f"{method_label(ref, 'none')}, train objects")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(POLICY_TITLES[policy])
        ax.set_ylabel("closed-loop success rate (95% CI)")
        _demo_axis(ax, xs_all)
        ax.legend(fontsize=7)
    return _save(fig, out / "success_vs_demos.png")


def error_vs_k(cells: list[dict[str, Any]], out: Path) -> Path | None:
    vinn = [c for c in cells if c["policy"] == "vinn" and c.get("mse_by_k")]
    if not vinn:
        return None
    largest = max(int(c["demos"]) for c in vinn)
    fig, axes = _figure(1, width=5.0)
    ax = axes[0]
    algos = sorted({c["algo"] for c in vinn}, key=lambda a: ALGO_ORDER.get(a, 9))
    for algo in algos:
        by: dict[int, list[float]] = defaultdict(list)
        for c in vinn:
            if c["algo"] == algo and int(c["demos"]) == largest:
                for k, v in c["mse_by_k"].items():
                    by[int(k)].append(float(v))
        ks = sorted(by)
        stats = np.array([mean_std(by[k]) for k in ks])
        style = dict(color="0.5", ls="--") if algo == "random" else {}
        ax.errorbar(ks, stats[:, 0], yerr=stats[:, 1], marker="o", capsize=3,
                    label=method_label("vinn", algo), **style)
    mean_cells = [float(c["mse"]) for c in cells if c["policy"] == "mean" and int(c["demos"]) == largest]
    if mean_cells:
        ax.axhline(np.mean(mean_cells), color="k", ls=":", label=method_label("mean", "none"))
    ax.set_xlabel("k (neighbours)")
    ax.set_ylabel("held-out action MSE (z-scored)")
    ax.set_title(f"VINN error vs k ({largest} demos)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out / "error_vs_k.png")


def _curve_points(curve: Any) -> tuple[list[float], list[float]]:
    """(steps, losses) from an encoder's curve.json ({"train": [...]} or a list of rows)."""
    rows = curve.get("train", curve.get("rows", [])) if isinstance(curve, dict) else curve
    pts = [(float(r["step"]), float(r["loss"])) for r in rows or []
           if isinstance(r, dict) and r.get("loss") not in (None, "")]
    return [p[0] for p in pts], [p[1] for p in pts]


def encoder_loss(curves: dict[str, Any], out: Path) -> Path | None:
    by_algo: dict[str, list[tuple[str, Any]]] = defaultdict(list)
    for name, curve in sorted(curves.items()):
        algo, _, seed = name.rpartition("-s")
        by_algo[algo].append((seed, curve))
    algos = sorted(by_algo, key=lambda a: ALGO_ORDER.get(a, 9))
    if not algos:
        return None
    fig, axes = _figure(len(algos), width=3.6)
    drawn = False
    for ax, algo in zip(axes, algos):
        for seed, curve in by_algo[algo]:
            steps, losses = _curve_points(curve)
            if steps:
                ax.plot(steps, losses, label=f"seed {seed}")
                drawn = True
        ax.set_title(f"{ALGO_NAMES.get(algo, algo)} training loss")
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("loss")
    return _save(fig, out / "encoder_loss.png") if drawn else None


def neighbour_strip(strip: dict[str, np.ndarray], title: str, path: Path) -> Path:
    """Rows: held-out frames (left) beside their retrieved neighbours, nearest first."""
    from matplotlib.figure import Figure

    q_imgs, nb_imgs = strip["query_images"], strip["neighbour_images"]
    nq, nk = nb_imgs.shape[0], nb_imgs.shape[1]
    fig = Figure(figsize=(1.6 * (nk + 1), 1.75 * nq + 0.4), dpi=DPI, layout="constrained")
    axes = fig.subplots(nq, nk + 1, squeeze=False)
    for i in range(nq):
        axes[i, 0].imshow(q_imgs[i])
        axes[i, 0].set_title(f"held out\nep {int(strip['query_episode'][i])} fr "
                             f"{int(strip['query_frame'][i])}", fontsize=7, color="C3")
        for j in range(nk):
            ax = axes[i, j + 1]
            if int(strip["neighbour_rows"][i, j]) < 0:
                ax.set_visible(False)
                continue
            ax.imshow(nb_imgs[i, j])
            ax.set_title(f"#{j + 1} ep {int(strip['neighbour_episode'][i, j])} fr "
                         f"{int(strip['neighbour_frame'][i, j])}\nd={float(strip['distances'][i, j]):.3g}",
                         fontsize=7)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)
