"""The failure table: how the closed-loop episodes that did not succeed ended, per method.

Each sim result's ``failures`` (``sim.evaluate.failure_counts``: "dropped", "tipped over",
"timed out", ...) is pooled over seeds, at the largest dataset size (and for the references,
which have none), so that "the policy pushes objects off the palm" and "it stalls" read apart.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from typing import Any

from holodex_cli.reporting.tables import SIM_REFERENCES, Table, method_key, method_label


def failure_table(cells: list[dict[str, Any]]) -> Table | None:
    """None when no sim result carries failure reasons (sweeps made before they were kept)."""
    sized = [c for c in cells if c.get("sim") and c["policy"] not in SIM_REFERENCES]
    largest = max((int(c["demos"]) for c in sized), default=0)
    pooled: dict[tuple[str, str, str], list[Any]] = defaultdict(lambda: [Counter(), 0, 0])
    for c in cells:
        if not c.get("sim") or (c["policy"] not in SIM_REFERENCES and int(c["demos"]) != largest):
            continue
        for objects in ("train", "unseen"):
            r = c["sim"].get(objects)
            if not r or "failures" not in r:
                continue
            acc = pooled[(c["policy"], c["algo"], objects)]
            acc[0].update(r["failures"])
            acc[1] += int(r["episodes"]) - int(r["successes"])
            acc[2] += int(r["episodes"])
    if not pooled:
        return None
    reasons = sorted({why for acc in pooled.values() for why in acc[0]},
                     key=lambda w: (-sum(acc[0][w] for acc in pooled.values()), w))
    rows, records = [], []
    for policy, algo, objects in sorted(pooled, key=lambda k: (method_key(k[0], k[1]), k[2] != "train")):
        counts, failed, episodes = pooled[(policy, algo, objects)]
        rows.append([method_label(policy, algo), objects, f"{failed}/{episodes}",
                     *(str(counts.get(why, 0)) for why in reasons)])
        records.append({"policy": policy, "algo": algo, "objects": objects, "failed": failed,
                        "episodes": episodes, **{why.replace(" ", "_"): counts.get(why, 0)
                                                 for why in reasons}})
    return Table(title=f"How closed-loop episodes failed ({largest} demos)",
                 columns=["method", "objects", "failed / episodes", *reasons], rows=rows,
                 records=records, note="failed episodes per reason, pooled over seeds")
