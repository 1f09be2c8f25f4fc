import csv
import io

import pytest

from holodex_cli.reporting.tables import (mean_std, method_label, mse_table, mse_vs_k_table,
                                          success_table, wilson)


def cell(seed, policy, algo, demos, mse, label=None, sim=None, mse_by_k=None):
    return {"id": f"s{seed}-{policy}-{algo}-d{demos}", "seed": seed, "policy": policy, "algo": algo,
            "demos": demos, "demos_label": label or str(demos), "mse": mse, "sim": sim,
            "mse_by_k": mse_by_k}


def sim(train, unseen, n=10):
    return {"task": "spin", "train": {"successes": train, "episodes": n},
            "unseen": {"successes": unseen, "episodes": n}}


def test_wilson_interval_known_values():
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson(10, 10)
    assert lo == pytest.approx(0.7225, abs=1e-4) and hi == pytest.approx(1.0)
    lo, hi = wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)


def test_mse_table_means_over_seeds_in_method_order():
    cells = [cell(0, "mean", "none", 2, 1.0), cell(1, "mean", "none", 2, 1.2),
             cell(0, "vinn", "byol", 2, 0.5), cell(1, "vinn", "byol", 2, 0.7),
             cell(0, "bc", "scratch", 2, 0.9), cell(0, "vinn", "byol", 5, 0.3, label="all"),
             cell(0, "vinn", "random", 2, 0.95)]
    t = mse_table(cells, k=5)
    assert t.columns == ["method", "2 demos", "all (5) demos"]
    assert [r[0] for r in t.rows] == ["VINN (BYOL)", "BC", "Mean action (ref.)",
                                      "VINN (random-init, ref.)"]
    assert t.rows[0] == ["VINN (BYOL)", "0.600 ± 0.141", "0.300"]
    assert t.rows[1] == ["BC", "0.900", "–"]
    recs = list(csv.DictReader(io.StringIO(t.to_csv())))
    byol2 = next(r for r in recs if r["algo"] == "byol" and r["demos"] == "2")
    assert float(byol2["mse_mean"]) == pytest.approx(0.6) and byol2["seeds"] == "2"
    md = t.to_markdown()
    assert "| VINN (BYOL) | 0.600 ± 0.141 | 0.300 |" in md


def test_success_table_pools_seeds_with_intervals():
    cells = [cell(0, "vinn", "byol", 5, 0.3, sim=sim(9, 7)), cell(1, "vinn", "byol", 5, 0.3, sim=sim(10, 8)),
             cell(0, "bc", "scratch", 5, 0.9, sim=sim(0, 0)), cell(0, "mean", "none", 5, 1.0)]
    t = success_table(cells)
    assert t is not None and "spin" in t.title
    assert t.columns == ["method", "5 demos: training objects", "5 demos: unseen objects"]
    lo, hi = wilson(19, 20)
    assert t.rows[0] == ["VINN (BYOL)", f"19/20 [{lo:.2f}–{hi:.2f}]", "15/20 [0.53–0.89]"]
    assert t.rows[1][0] == "BC" and t.rows[1][1].startswith("0/10 [0.00–")
    assert len(t.rows) == 2  # the mean predictor is not a closed-loop policy
    assert success_table([cell(0, "vinn", "byol", 5, 0.3)]) is None


def test_mse_vs_k_uses_the_largest_size():
    cells = [cell(0, "vinn", "byol", 2, 0.5, mse_by_k={"1": 0.9, "5": 0.5}),
             cell(0, "vinn", "byol", 5, 0.3, mse_by_k={"1": 0.6, "5": 0.3}),
             cell(1, "vinn", "byol", 5, 0.5, mse_by_k={"1": 0.8, "5": 0.5})]
    t = mse_vs_k_table(cells)
    assert "5 demos" in t.title and t.columns == ["encoder", "k = 1", "k = 5"]
    m, s = mean_std([0.6, 0.8])
    assert t.rows == [["VINN (BYOL)", f"{m:.3f} ± {s:.3f}", "0.400 ± 0.141"]]


def test_labels():
    assert method_label("bc-rep", "mocov3") == "BC-Rep (MoCo v3)"
    assert method_label("vinn", "vicreg") == "VINN (VICReg)"


def test_sim_references_fill_every_size_column():
    cells = [cell(0, "vinn", "byol", 2, 0.5, sim=sim(3, 2)), cell(0, "vinn", "byol", 5, 0.3, sim=sim(6, 5)),
             cell(0, "teacher", "none", 0, None, label="-", sim=sim(10, 9)),
             cell(1, "teacher", "none", 0, None, label="-", sim=sim(9, 9))]
    t = success_table(cells)
    assert t.columns[1:] == ["2 demos: training objects", "2 demos: unseen objects",
                             "5 demos: training objects", "5 demos: unseen objects"]
    teacher = t.rows[-1]
    assert teacher[0] == "Scripted teacher (privileged, ref.)"
    assert teacher[1] == teacher[3] and teacher[1].startswith("19/20")
    assert teacher[2].startswith("18/20")
    assert "0 demos" not in " ".join(mse_table(cells).columns)
