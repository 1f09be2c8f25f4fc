"""The ablate and report commands: --json on stdout, one-line errors, merge of shards."""

import json

import pytest

from holodex_cli.cli import main

TINY = ["--algos", "byol", "--policies", "vinn,bc-rep", "--demos", "1,all", "--seeds", "1",
        "--k", "1,3", "--backbone", "small", "--image-size", "32", "--steps", "2",
        "--batch-size", "16", "--head-dim", "32", "--bc-steps", "2", "--sim-episodes", "0"]


def run(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(["-q", *argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_ablate_shards_merge_and_report_as_json(sweep_dataset, tmp_path, capsys):
    codes = []
    for i in range(2):
        code, out, _ = run(["ablate", str(sweep_dataset), "--out", str(tmp_path / f"s{i}"),
                            "--shard", f"{i}/2", "--json", *TINY], capsys)
        codes.append(code)
        summary = json.loads(out)  # exactly one JSON document on stdout
        assert summary["shard"] == f"{i}/2"
    assert codes == [0, 0]
    code, out, _ = run(["ablate", "--merge", str(tmp_path / "s0"), str(tmp_path / "s1"),
                        "--out", str(tmp_path / "all"), "--json"], capsys)
    assert code == 0 and json.loads(out)["cells"] == 2 * 4  # VINN, BC-Rep, random VINN, mean
    code, out, _ = run(["report", str(tmp_path / "all"), "--out", str(tmp_path / "rep"), "--json"],
                       capsys)
    rep = json.loads(out)
    assert code == 0 and rep["cells"] == 8 and rep["html"].endswith("report.html")
    assert {t["title"].split(",")[0] for t in rep["tables"]} >= {"Held-out action MSE"}


@pytest.mark.parametrize("argv, message, exit_code", [
    (["--algos", "byol,dino"], "unknown algorithm(s) dino", 3),
    (["--demos", "1,50"], "--demos 50 asks for more demos than exist", 3),
    (["--shard", "3/2"], "--shard 3/2: need 0 <= i < n", 3),
    (["--augment", "zoom"], "unknown augmentation preset 'zoom'; choose one of holodex, vinn", 3),
    (["--input-stage", "hsv"], "unknown input stage 'hsv'; choose one of rgb, standardize, gray", 3),
])
def test_bad_options_give_one_line_and_an_exit_code(sweep_dataset, tmp_path, capsys, argv,
                                                    message, exit_code):
    code, out, err = run(["ablate", str(sweep_dataset), "--out", str(tmp_path / "sw"), *TINY, *argv],
                         capsys)
    assert code == exit_code and out == ""
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) <= 2  # one message (rich may wrap it once)


def test_augment_reaches_every_encoder_of_the_sweep(sweep_dataset, tmp_path, capsys):
    tiny = [a for a in TINY]
    tiny[tiny.index("--policies") + 1], tiny[tiny.index("--demos") + 1] = "vinn", "all"
    code, _, err = run(["ablate", str(sweep_dataset), "--out", str(tmp_path / "sw"), *tiny,
                        "--augment", "vinn"], capsys)
    assert code == 0, err
    sweep = json.loads((tmp_path / "sw" / "manifest.json").read_text())
    assert sweep["config"]["encoder_options"] == {"augment": "vinn"}
    encoders = list((tmp_path / "sw" / "encoders").glob("*/manifest.json"))
    assert encoders and {json.loads(m.read_text())["config"]["augment"] for m in encoders} == {"vinn"}


def test_the_input_stage_reaches_every_encoder_and_the_random_reference(sweep_dataset, tmp_path,
                                                                       capsys):
    tiny = [a for a in TINY]
    tiny[tiny.index("--algos") + 1] = "byol,random"
    tiny[tiny.index("--policies") + 1], tiny[tiny.index("--demos") + 1] = "vinn", "all"
    code, _, err = run(["ablate", str(sweep_dataset), "--out", str(tmp_path / "sw"), *tiny,
                        "--input-stage", "gray", "--augment", "vinn"], capsys)
    assert code == 0, err
    sweep = json.loads((tmp_path / "sw" / "manifest.json").read_text())
    assert sweep["config"]["encoder_options"] == {"augment": "vinn", "input_stage": "gray"}
    specs = {m.parent.name: json.loads(m.read_text())["spec"]
             for m in (tmp_path / "sw" / "encoders").glob("*/manifest.json")}
    assert {s["algo"] for s in specs.values()} == {"byol", "random"}
    assert {s["input_stage"] for s in specs.values()} == {"gray"}


def test_report_of_a_missing_sweep(tmp_path, capsys):
    code, _, err = run(["report", str(tmp_path / "nope"), "--out", str(tmp_path / "rep")], capsys)
    assert code == 2 and "no such sweep" in err


def test_report_tables_go_to_stdout_and_fit_a_log_file(sweep_dataset, tmp_path, capsys):
    """Off a terminal the report's wide tables keep their cells (rich would cut them to "…" at
    80 columns), on stdout with the result line; stderr keeps only progress."""
    code, _, _ = run(["ablate", str(sweep_dataset), "--out", str(tmp_path / "sw"), "--json", *TINY],
                     capsys)
    assert code == 0
    with pytest.raises(SystemExit) as e:
        main(["report", str(tmp_path / "sw"), "--out", str(tmp_path / "rep")])
    cap = capsys.readouterr()
    assert e.value.code == 0
    assert "Held-out action MSE" in cap.out and "report: " in cap.out
    assert "Held-out action MSE" not in cap.err
    table = [line for line in cap.out.splitlines() if "VINN (BYOL)" in line]
    assert table and not any("…" in line for line in table)


class _Recorder:
    """A progress factory that records each task's name, its advances and the ETAs it is given."""

    def __init__(self):
        self.tasks = []

    def __call__(self, description="", total=None, unit="it"):
        import contextlib

        rec = self

        class Task:
            def __init__(self):
                self.description, self.total, self.unit = description, total, unit
                self.done, self.etas = 0, []

            def advance(self, amount=1, **fields):
                self.done += amount

            def set_total(self, total):
                self.total = total

            def set_eta(self, seconds):
                self.etas.append(seconds)

        task = Task()
        rec.tasks.append(task)
        return contextlib.nullcontext(task)


def test_sweep_names_its_stages_and_gives_an_eta_after_every_cell(sweep_dataset, tmp_path,
                                                                 monkeypatch):
    """Every long stage of a sweep is a named task (a bar, or plain lines off a terminal), the
    closed-loop evaluations included; the sweep's bar gets an ETA after each cell."""
    from holodex_cli.ablation import adapters, run_sweep, runner
    from tests.ablation.conftest import tiny_config

    def fake_eval(policy, task, episodes, seed, objects, progress, control="ramp"):
        with progress("eval spin", total=episodes, unit="ep") as bar:
            bar.advance(episodes)
        return {"objects": objects, "episodes": episodes, "successes": 0, "retrieval": None,
                "rate": 0.0, "ci95": [0.0, 0.5], "time_to_success_s": {"mean": None, "median": None},
                "failures": {"timeout": episodes}, "outcomes": []}

    monkeypatch.setattr(runner, "_resolve_sim", lambda config, dataset: ("spin", "sim on"))
    monkeypatch.setattr(adapters, "sim_evaluate", fake_eval)
    monkeypatch.setattr(adapters, "sim_reference", lambda policy, dataset_path: policy)
    progress = _Recorder()
    cfg = tiny_config(policies=["vinn", "bc"], demos=["all"], seeds=1, sim_episodes=2,
                      sim_unseen=False)
    summary = run_sweep(sweep_dataset, tmp_path / "sw", cfg, progress=progress)
    names = [t.description for t in progress.tasks]
    sweep = next(t for t in progress.tasks if t.description == "ablate")
    assert sweep.unit == "cell" and sweep.done == summary["cells_computed"] > 0
    assert len(sweep.etas) == sweep.done and sweep.etas[-1] == 0.0  # nothing left after the last
    assert all(e is not None and e >= 0 for e in sweep.etas)
    assert "embedding frames (byol-s0)" in names and "train byol" in names
    assert "closed loop s0-vinn-byol-d4, train objects" in names  # 5 episodes, 1 held out
    assert "BC seed 0, 4 demos" in names and "closed loop s0-bc-scratch-d4, train objects" in names
    assert any(n.startswith("closed loop s0-teacher") for n in names)
