import csv
import json

import numpy as np
import pytest

from holodex_cli.ablation.store import SweepStore
from holodex_cli.errors import InputError, UsageError
from holodex_cli.reporting.report import build_report
from tests.reporting.test_tables import cell, sim


def make_sweep(path, cells, fingerprint="abc", curves=None, strip=False):
    fields = {"config": {"algos": ["byol"], "policies": ["vinn", "bc"], "k": [1, 5],
                         "backbone": "small", "image_size": 32, "encoder_steps": 3},
              "protocol": {"policy_k": 5}, "protocol_fingerprint": fingerprint,
              "dataset": {"path": "/data/ds", "sha256": "d1", "num_episodes": 6, "num_frames": 60},
              "sizes": [{"demos": 1, "label": "1"}, {"demos": 5, "label": "all"}],
              "sim": {"task": "spin", "note": "closed-loop scores on sim task spin"}}
    store, _ = SweepStore.create_or_resume(path, fields)
    for c in cells:
        store.write_cell(c)
    for name, curve in (curves or {}).items():
        store.write_curve(name, curve)
    if strip:
        rng = np.random.default_rng(0)
        rel = store.write_neighbours(
            "s0-vinn-byol-d5", camera=np.array("cam_1"), query_rows=np.array([3, 9]),
            query_images=rng.integers(0, 255, (2, 16, 16, 3), dtype=np.uint8),
            query_episode=np.array([4, 4]), query_frame=np.array([3, 9]),
            neighbour_rows=np.array([[1, 2], [5, -1]]),
            neighbour_images=rng.integers(0, 255, (2, 2, 16, 16, 3), dtype=np.uint8),
            neighbour_episode=np.array([[0, 0], [1, -1]]), neighbour_frame=np.array([[1, 2], [0, -1]]),
            distances=np.array([[0.1, 0.2], [0.3, np.inf]]))
        c = json.loads(store.cell_path("s0-vinn-byol-d5").read_text())
        c["neighbours"] = rel
        store.write_cell(c)
    store.write_results()
    return store


CELLS = [cell(0, "vinn", "byol", 5, 0.3, label="all", sim=sim(9, 7), mse_by_k={"1": 0.5, "5": 0.3}),
         cell(1, "vinn", "byol", 5, 0.4, label="all", sim=sim(8, 6), mse_by_k={"1": 0.6, "5": 0.4}),
         cell(0, "vinn", "byol", 1, 0.8, sim=sim(3, 1), mse_by_k={"1": 0.9, "5": 0.8}),
         cell(0, "bc", "scratch", 5, 0.9, label="all", sim=sim(1, 0)),
         cell(0, "mean", "none", 5, 1.0, label="all")]


def test_report_from_a_sweep_with_sim_results(tmp_path):
    curves = {"byol-s0": {"train": [{"step": 1, "loss": 3.0}, {"step": 2, "loss": 2.0}]}}
    make_sweep(tmp_path / "sw", CELLS, curves=curves, strip=True)
    r = build_report([tmp_path / "sw"], tmp_path / "rep")
    rows = list(csv.DictReader(open(r["tables_csv"]["success"])))
    byol = [x for x in rows if x["algo"] == "byol" and x["demos"] == "5"]
    assert {x["objects"]: (int(x["successes"]), int(x["episodes"])) for x in byol} == \
        {"train": (17, 20), "unseen": (13, 20)}
    figs = {f.split("/")[-1] for f in r["figures"]}
    assert {"success_vs_demos.png", "error_vs_demos.png", "error_vs_k.png", "encoder_loss.png",
            "neighbours_byol.png"} <= figs
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "17/20" in md and "![" in md and "figures/success_vs_demos.png" in md
    html = (tmp_path / "rep" / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(figs)
    manifest = json.loads((tmp_path / "rep" / "manifest.json").read_text())
    assert manifest["kind"] == "report" and manifest["cells"] == len(CELLS)


def test_report_combines_shards_and_refuses_foreign_sweeps(tmp_path):
    make_sweep(tmp_path / "a", CELLS[:2])
    make_sweep(tmp_path / "b", CELLS[2:])
    r = build_report([tmp_path / "a", tmp_path / "b"], tmp_path / "rep")
    assert r["cells"] == len(CELLS)
    make_sweep(tmp_path / "other", CELLS[:1], fingerprint="zzz")
    with pytest.raises(UsageError, match="different protocol settings"):
        build_report([tmp_path / "a", tmp_path / "other"], tmp_path / "rep2")


def test_report_of_an_empty_sweep_is_a_clear_error(tmp_path):
    make_sweep(tmp_path / "sw", [])
    with pytest.raises(InputError, match="no finished cells yet"):
        build_report([tmp_path / "sw"], tmp_path / "rep")
    with pytest.raises(InputError, match="not a holodex sweep|no such sweep"):
        build_report([tmp_path / "nothing"], tmp_path / "rep")


def _sections(md):
    return [line[3:] for line in md.splitlines() if line.startswith("## ")]


def test_the_report_opens_with_a_verdict_in_words(tmp_path):
    make_sweep(tmp_path / "sw", CELLS)
    build_report([tmp_path / "sw"], tmp_path / "rep")
    md = (tmp_path / "rep" / "report.md").read_text()
    assert _sections(md)[0] == "Verdict"
    line = md.split("## Verdict", 1)[1].strip().splitlines()[0]
    # VINN 17/20 (two seeds) against BC 1/10 (one) at 5 demos, training objects
    assert line.startswith("Verdict: with 5 demos, on the training objects, VINN (BYOL) with 17/20 "
                           "(85%, 95% interval 64–95%) closed-loop successes wins, 75 points above "
                           "the next best, BC"), line
    assert "1/10 (10%" in line and "on unseen objects 13/20 against 0/10" in line


def test_plots_over_sizes_need_two_sizes_and_k_needs_a_weighting_that_uses_it(tmp_path):
    one_size = [c for c in CELLS if c["demos"] == 5]
    make_sweep(tmp_path / "sw", one_size)
    manifest = json.loads((tmp_path / "sw" / "manifest.json").read_text())
    manifest["config"]["weighting"] = "nearest"
    (tmp_path / "sw" / "manifest.json").write_text(json.dumps(manifest))
    r = build_report([tmp_path / "sw"], tmp_path / "rep")
    figs = {f.split("/")[-1] for f in r["figures"]}
    assert not figs & {"success_vs_demos.png", "error_vs_demos.png", "error_vs_k.png"}, figs
    assert "mse_vs_k" not in r["tables_csv"]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "Number of neighbours" not in _sections(md)
    assert "under the `nearest` weighting only the nearest frame acts" in md
    assert "Compare VINN with a random demo frame, not the mean action" in md
    # with two sizes and a weighting that uses k, all three come back
    make_sweep(tmp_path / "sw2", CELLS)
    r2 = build_report([tmp_path / "sw2"], tmp_path / "rep2")
    figs2 = {f.split("/")[-1] for f in r2["figures"]}
    assert {"success_vs_demos.png", "error_vs_demos.png", "error_vs_k.png"} <= figs2
