"""The report's opening line: which policy wins, by how much, with 95% intervals.

Closed-loop success decides where the sweep has it: the policies under study (VINN with a trained
encoder, BC-Rep, BC; not the references) at the largest dataset size, on the training objects,
pooled over seeds. The winner's rate and the runner-up's come with Wilson intervals, their
difference with Newcombe's hybrid score interval (the Wilson intervals combined, method 10 of
Newcombe 1998), so "wins" is only said when that interval is above 0. Without closed-loop scores
the line says so and names the best offline figure instead (the held-out 1 s action error of the
nearest frame for VINN, beside a random demo frame's).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

from holodex_cli.reporting.tables import mean_std, method_key, method_label, wilson

CONTENDERS = ("vinn", "act", "diffusion", "bc-rep", "bc")  # the policies under study; everything else is a reference


def difference_interval(s1: int, n1: int, s2: int, n2: int) -> tuple[float, float]:
    """95% interval of p1 - p2 (Newcombe's hybrid score interval from the two Wilson intervals)."""
    p1, p2 = s1 / n1, s2 / n2
    l1, u1 = wilson(s1, n1)
    l2, u2 = wilson(s2, n2)
    d = p1 - p2
    return (d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
            d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2))


def _is_contender(c: dict[str, Any]) -> bool:
    return c["policy"] in CONTENDERS and c["algo"] != "random"


def _pooled_success(cells: list[dict[str, Any]], objects: str, demos: int
                    ) -> dict[tuple[str, str], list[int]]:
    out: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    for c in cells:
        r = (c.get("sim") or {}).get(objects)
        if r and _is_contender(c) and int(c["demos"]) == demos:
            out[(c["policy"], c["algo"])][0] += int(r["successes"])
            out[(c["policy"], c["algo"])][1] += int(r["episodes"])
    return {m: v for m, v in out.items() if v[1] > 0}


def _rate(s: int, n: int) -> str:
    lo, hi = wilson(s, n)
    return f"{s}/{n} ({100 * s / n:.0f}%, 95% interval {100 * lo:.0f}–{100 * hi:.0f}%)"


def verdict(cells: list[dict[str, Any]]) -> str:
    """One line, in words; see the module docstring."""
    sized = [c for c in cells if _is_contender(c) and c.get("sim")]
    if sized:
        largest = max(int(c["demos"]) for c in sized)
        train = _pooled_success(cells, "train", largest)
        ranked = sorted(train.items(), key=lambda kv: (-kv[1][0] / kv[1][1], method_key(*kv[0])))
        (best, (s1, n1)) = ranked[0]
        head = f"{method_label(*best)} with {_rate(s1, n1)} closed-loop successes"
        if len(ranked) == 1:
            return f"Verdict: only {head} on the training objects was scored ({largest} demos)."
        (second, (s2, n2)) = ranked[1]
        lo, hi = difference_interval(s1, n1, s2, n2)
        gap = (f"{100 * (s1 / n1 - s2 / n2):.0f} points above the next best, {method_label(*second)} "
               f"with {_rate(s2, n2)} (difference 95% interval {100 * lo:+.0f} to {100 * hi:+.0f} "
               f"points)")
        unseen = _pooled_success(cells, "unseen", largest)
        also = ""
        if best in unseen and second in unseen:
            also = (f"; on unseen objects {unseen[best][0]}/{unseen[best][1]} against "
                    f"{unseen[second][0]}/{unseen[second][1]}")
        if lo > 0:
            return (f"Verdict: with {largest} demos, on the training objects, {head} wins, "
                    f"{gap}{also}.")
        return (f"Verdict: no clear winner with {largest} demos: on the training objects {head} "
                f"leads, {gap}, an interval that includes no difference{also}.")
    return "Verdict: no closed-loop scores in this sweep (no sim task); offline: " + _offline_verdict(cells)


def _offline_verdict(cells: list[dict[str, Any]]) -> str:
    vinn = [c for c in cells if c["policy"] == "vinn" and c.get("one_second")]
    if not vinn:
        return ("the held-out action error is the only figure, and it does not say which policy "
                "works in closed loop (see \"Offline action error\").")
    largest = max(int(c["demos"]) for c in vinn)
    by: dict[str, list[dict[str, float]]] = defaultdict(list)
    for c in vinn:
        if int(c["demos"]) == largest:
            by[c["algo"]].append(c["one_second"])
    scored = {a: (mean_std([f["nearest"] for f in fs]), mean_std([f["random_pick"] for f in fs])[0],
                  len(fs)) for a, fs in by.items()}
    best = min(scored, key=lambda a: scored[a][0][0])
    (m, s), chance, n = scored[best]
    spread = f" ± {s:.2f} over {n} seeds" if n > 1 else ""
    return (f"{method_label('vinn', best)} has the lowest 1 s action error of the nearest frame with "
            f"{largest} demos, {m:.2f}{spread} against a random demo frame's {chance:.2f} "
            f"({100 * (1 - m / chance):.0f}% less), the figure that tracks closed-loop success.")


__all__ = ["CONTENDERS", "difference_interval", "verdict"]
