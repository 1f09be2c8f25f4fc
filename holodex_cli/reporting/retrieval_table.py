"""The retrieval-quality table: how far the demo frame each VINN policy acted on was from the
live episode, in the object's privileged pose, next to the best frame its database held.

Figures come from each cell's ``sim[objects]["retrieval"]`` (``holodex_cli.sim.retrieval_quality``):
medians over episodes, of the first control tick and of each episode's mean over ticks.
"""

from __future__ import annotations

from typing import Any

from holodex_cli.reporting.tables import Table, method_key, method_label


# every pose-error key a task's ``pose_error`` returns, in words (``sim.tasks``)
UNITS = {"position_mm": "position {:.1f} mm", "angle_deg": "angle {:.1f}°", "yaw_deg": "yaw {:.1f}°",
         "goal_deg": "post angle error {:.1f}°"}


def _words(key: str) -> str:
    """A key no task has told this table about, as words: ``lift_mm`` -> ``lift {:.2f} mm``."""
    name, _, unit = key.rpartition("_")
    units = {"mm": " mm", "deg": "°", "rad": " rad", "m": " m"}
    if name and unit in units:
        return name.replace("_", " ") + " {:.2f}" + units[unit]
    return key.replace("_", " ") + " {:.2f}"


def _fmt(errors: dict[str, float]) -> str:
    return ", ".join(UNITS.get(k, _words(k)).format(v) for k, v in errors.items())


def retrieval_table(cells: list[dict[str, Any]]) -> Table | None:
    rows, records = [], []
    found = [c for c in cells if c["policy"] == "vinn" and c.get("sim")]
    if not found:
        return None
    largest = max(int(c["demos"]) for c in found)
    for c in sorted((c for c in found if int(c["demos"]) == largest),
                    key=lambda c: (method_key(c["policy"], c["algo"]), c["seed"])):
        for objects in ("train", "unseen"):
            r = (c["sim"].get(objects) or {}).get("retrieval")
            if not r:
                continue
            rows.append([f"{method_label(c['policy'], c['algo'])}, seed {c['seed']}", objects,
                         _fmt(r["policy"]["first_tick"]), _fmt(r["policy"]["mean"]),
                         _fmt(r["best_demo"]["first_tick"]), _fmt(r["best_demo"]["mean"])])
            records.append({"cell": c["id"], "algo": c["algo"], "seed": c["seed"],
                            "objects": objects, "demos": largest, **{
                                f"{who}_{when}_{k}": v for who in ("policy", "best_demo")
                                for when, errs in r[who].items() for k, v in errs.items()}})
    if not rows:
        return None
    return Table(title=f"Retrieval quality in closed loop ({largest} demos)",
                 columns=["policy", "objects", "acted-on frame: first tick", "acted-on frame: mean",
                          "best frame in database: first tick", "best frame: mean"],
                 rows=rows, records=records,
                 note="privileged object-pose error of the demo frame the policy acted on; medians "
                      "over episodes")
