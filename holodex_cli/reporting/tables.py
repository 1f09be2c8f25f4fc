"""The report's tables, built from sweep cells: plain data, rendered to Markdown, CSV or rich.

- MSE: held-out action MSE (z-scored) per method x dataset size, mean ± std over seeds.
- Success: closed-loop successes pooled over seeds with a Wilson 95% interval, per method x
  dataset size on the training objects, and on unseen objects, the shape of the paper's table.
- Error vs k: VINN's MSE per encoder x k at the largest dataset size (left out under the
  ``nearest`` weighting, where only the nearest frame acts and every k scores the same).
- 1 s action error: the nearest frame's action over one second against the held-out frames',
  per VINN encoder x dataset size, beside a random demo frame's and the mean action's.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Iterable

from holodex_cli.models.ssl import METHODS
from holodex_cli.stats import wilson_interval as wilson

ALGO_NAMES = {**{a: m.label for a, m in METHODS.items()}, "random": "random-init encoder"}  # SSL registry's labels
# the peers between VINN and BC-Rep; a random-init encoder's VINN after the mean action (+4)
POLICY_ORDER = {"vinn": 0, "act": 0.3, "diffusion": 0.6, "bc-rep": 1, "bc": 2, "mean": 3, "teacher": 10,
                "random-policy": 11,
                "replay": 12, "state-nn": 13}
# sim-only references, no dataset size (demos 0)
SIM_REFERENCES = ("teacher", "random-policy", "replay", "state-nn")
PEER_TITLES = {"act": "ACT (LeRobot)", "diffusion": "Diffusion Policy (LeRobot)"}
ALGO_ORDER = {a: i for i, a in enumerate([*METHODS, "scratch", "random", "none"])}


def method_label(policy: str, algo: str) -> str:
    if policy == "teacher":
        return "Scripted teacher (privileged, ref.)"
    if policy == "random-policy":
        return "Random actions (ref.)"
    if policy == "replay":
        return "Blind replay of a demo (ref.)"
    if policy == "state-nn":
        return "Joint-state nearest neighbour (ref.)"
    if policy == "mean":
        return "Mean action (ref.)"
    if policy == "bc":
        return "BC"
    if policy in PEER_TITLES:
        return PEER_TITLES[policy]
    name = ALGO_NAMES.get(algo, algo)
    if algo == "random":
        return "VINN (random-init, ref.)"
    return f"{'VINN' if policy == 'vinn' else 'BC-Rep'} ({name})"


def method_key(policy: str, algo: str) -> tuple[int, int]:
    return POLICY_ORDER.get(policy, 9) + (4 if algo == "random" else 0), ALGO_ORDER.get(algo, 9)


def mean_std(values: list[float]) -> tuple[float, float]:
    n = len(values)
    m = sum(values) / n
    s = math.sqrt(sum((v - m) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return m, s


def mean_cell(values: list[float]) -> tuple[str, float, float]:
    """A table cell over seeds: ("0.412 ± 0.031", mean, std), or the mean alone for one seed."""
    m, s = mean_std(values)
    return (f"{m:.3f} ± {s:.3f}" if len(values) > 1 else f"{m:.3f}"), m, s


def mean_row(label: str, columns: list[tuple[list[float] | None, dict[str, Any]]]
             ) -> tuple[list[str], list[dict[str, Any]]]:
    """One table row over seeds: ``label`` then a ``mean_cell`` per column ("–" where a column
    has no values), and a CSV record per filled column (its ``record`` keys plus mean, std, seeds)."""
    row, records = [label], []
    for vals, record in columns:
        if not vals:
            row.append("–")
            continue
        text, m, s = mean_cell(vals)
        row.append(text)
        records.append({**record, "mse_mean": m, "mse_std": s, "seeds": len(vals)})
    return row, records


@dataclass
class Table:
    title: str
    columns: list[str]
    rows: list[list[str]]  # display strings, first column is the row label
    records: list[dict[str, Any]] = field(default_factory=list)  # long-form numbers (CSV)
    note: str = ""

    def to_markdown(self) -> str:
        head = "| " + " | ".join(self.columns) + " |"
        sep = "|" + "|".join(["---"] + [":---:"] * (len(self.columns) - 1)) + "|"
        body = ["| " + " | ".join(r) + " |" for r in self.rows]
        out = [f"**{self.title}**", "", head, sep, *body]
        if self.note:
            out += ["", f"_{self.note}_"]
        return "\n".join(out)

    def to_csv(self) -> str:
        buf = io.StringIO()
        if self.records:
            w = csv.DictWriter(buf, fieldnames=list(self.records[0]), lineterminator="\n")
            w.writeheader()
            w.writerows(self.records)
        return buf.getvalue()


def _sizes(cells: Iterable[dict[str, Any]]) -> list[tuple[int, str]]:
    return sorted({(int(c["demos"]), str(c.get("demos_label", c["demos"]))) for c in cells
                   if int(c["demos"]) > 0})


def _size_header(demos: int, label: str) -> str:
    return f"all ({demos}) demos" if label == "all" else f"{demos} demo{'s' if demos != 1 else ''}"


def mse_table(cells: list[dict[str, Any]], k: int | None = None) -> Table:
    groups: dict[tuple[str, str, int], list[float]] = defaultdict(list)
    for c in cells:
        if c.get("mse") is not None:
            groups[(c["policy"], c["algo"], int(c["demos"]))].append(float(c["mse"]))
    sizes = _sizes(cells)
    methods = sorted({(p, a) for p, a, _ in groups}, key=lambda m: method_key(*m))
    rows, records = [], []
    for policy, algo in methods:
        row, recs = mean_row(method_label(policy, algo), [
            (groups.get((policy, algo, d)), {"policy": policy, "algo": algo, "demos": d,
                                             "demos_label": label}) for d, label in sizes])
        rows.append(row)
        records += recs
    kk = f" (VINN at k = {k})" if k else ""
    return Table(title=f"Held-out action MSE, z-scored per dimension{kk}",
                 columns=["method"] + [_size_header(d, lab) for d, lab in sizes], rows=rows,
                 records=records,
                 note="mean ± std over seeds; lower is better; an averaging predictor (BC) is "
                      "judged against the mean action, a single-nearest VINN against a random "
                      "demo frame (about the mean action's + 1.0)")


def _pooled(cells: list[dict[str, Any]], objects: str) -> dict[tuple[str, str, int], list[int]]:
    out: dict[tuple[str, str, int], list[int]] = defaultdict(lambda: [0, 0, 0])
    for c in cells:
        sim = c.get("sim") or {}
        r = sim.get(objects)
        if r:
            acc = out[(c["policy"], c["algo"], int(c["demos"]))]
            acc[0] += int(r["successes"])
            acc[1] += int(r["episodes"])
            acc[2] += 1
    return out


def success_table(cells: list[dict[str, Any]]) -> Table | None:
    """Successes / trials (pooled over seeds) with 95% intervals; None without sim results."""
    train, unseen = _pooled(cells, "train"), _pooled(cells, "unseen")
    if not train and not unseen:
        return None
    sizes = _sizes(c for c in cells if c.get("sim"))
    methods = sorted({(p, a) for p, a, _ in list(train) + list(unseen)}, key=lambda m: method_key(*m))
    task = next((c["sim"].get("task") for c in cells if c.get("sim")), "")
    columns = ["method"]
    for d, label in sizes:
        columns.append(f"{_size_header(d, label)}: training objects")
        if unseen:
            columns.append(f"{_size_header(d, label)}: unseen objects")
    rows, records = [], []
    for policy, algo in methods:
        row = [method_label(policy, algo)]
        for d, label in sizes:
            for objects, table in (("train", train), ("unseen", unseen)):
                if objects == "unseen" and not unseen:
                    continue
                # references without a dataset size read the same in every column
                acc = table.get((policy, algo, 0 if policy in SIM_REFERENCES else d))
                if not acc or acc[1] == 0:
                    row.append("–")
                    continue
                s, n, seeds = acc
                lo, hi = wilson(s, n)
                row.append(f"{s}/{n} [{lo:.2f}–{hi:.2f}]")
                records.append({"policy": policy, "algo": algo, "demos": d, "demos_label": label,
                                "objects": objects, "successes": s, "episodes": n,
                                "rate": s / n, "ci95_low": lo, "ci95_high": hi, "seeds": seeds})
        rows.append(row)
    return Table(title=f"Closed-loop success on sim task {task}", columns=columns, rows=rows,
                 records=records,
                 note="successes / episodes pooled over seeds, [Wilson 95% interval]")


def mse_vs_k_table(cells: list[dict[str, Any]]) -> Table | None:
    vinn = [c for c in cells if c["policy"] == "vinn" and c.get("mse_by_k")]
    if not vinn:
        return None
    largest = max(int(c["demos"]) for c in vinn)
    vinn = [c for c in vinn if int(c["demos"]) == largest]
    ks = sorted({int(k) for c in vinn for k in c["mse_by_k"]})
    by: dict[tuple[str, int], list[float]] = defaultdict(list)
    for c in vinn:
        for k, v in c["mse_by_k"].items():
            by[(c["algo"], int(k))].append(float(v))
    algos = sorted({a for a, _ in by}, key=lambda a: ALGO_ORDER.get(a, 9))
    rows, records = [], []
    for a in algos:
        row, recs = mean_row(method_label("vinn", a),
                             [(by.get((a, k)), {"algo": a, "k": k, "demos": largest}) for k in ks])
        rows.append(row)
        records += recs
    return Table(title=f"VINN held-out MSE vs k ({largest} demos)",
                 columns=["encoder"] + [f"k = {k}" for k in ks], rows=rows, records=records,
                 note="mean ± std over seeds")


def one_second_table(cells: list[dict[str, Any]]) -> Table | None:
    """VINN's held-out 1 s action error (``metrics.one_second_error``) per encoder x size, with
    the chance levels of the same frames; None for sweeps made before it was kept."""
    vinn = [c for c in cells if c["policy"] == "vinn" and c.get("one_second")]
    if not vinn:
        return None
    sizes = _sizes(vinn)
    by: dict[tuple[str, int], list[float]] = defaultdict(list)
    chance: dict[tuple[str, int], list[float]] = defaultdict(list)
    for c in vinn:
        f, d = c["one_second"], int(c["demos"])
        by[(c["algo"], d)].append(float(f["nearest"]))
        if c["algo"] == min((x["algo"] for x in vinn if x["seed"] == c["seed"] and int(x["demos"]) == d),
                            key=lambda a: ALGO_ORDER.get(a, 9)):  # one per seed and size
            chance[("random_pick", d)].append(float(f["random_pick"]))
            chance[("mean_action", d)].append(float(f["mean_action"]))
    algos = sorted({a for a, _ in by}, key=lambda a: (a == "random", ALGO_ORDER.get(a, 9)))
    labels = {"random_pick": "A random demo frame (chance, ref.)", "mean_action": "Mean action (ref.)"}
    rows, records = [], []
    for key, label, source in ([(a, method_label("vinn", a), by) for a in algos]
                               + [(r, labels[r], chance) for r in labels]):
        row, recs = mean_row(label, [(source.get((key, d)), {"predictor": key, "demos": d,
                                                             "demos_label": lab})
                                     for d, lab in sizes])
        rows.append(row)
        records += recs
    steps = vinn[0]["one_second"].get("frames_ahead")
    return Table(title=f"Held-out action error over 1 s ({steps} frames), z-scored per dimension",
                 columns=["predictor"] + [_size_header(d, lab) for d, lab in sizes], rows=rows,
                 records=records,
                 note="the nearest demo frame's own action s[t*+1 s] - s[t*] against the held-out "
                      "frame's; mean ± std over seeds; lower is better; a useful retrieval beats "
                      "a random demo frame")
