"""holodex rerun: an artefact remade from its saved config and inputs, content hashes compared."""

import json
import shutil

import numpy as np
import pytest

from holodex_cli.cli import main
from holodex_cli.errors import EXIT_EXISTS, EXIT_INPUT, EXIT_INTEGRITY, EXIT_USAGE
from tests.io.recordings import Cam, Spec, write_recording
from tests.commands.cli import run
from tests.thread_counts import _restore_thread_counts  # noqa: F401 (autouse fixture)


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    """recordings -> dataset -> encoder (CPU, 4 steps) -> index -> policy bundle, via the CLI."""
    root = tmp_path_factory.mktemp("pipeline")
    recs = [write_recording(root / f"ep_{i}.mcap", Spec(cams=[Cam()], duration=1.6)) for i in range(3)]
    steps = [
        ["ingest", *recs, "--out", root / "ds", "--size", "16", "--skip", "1"],
        ["train-encoder", root / "ds", "--out", root / "enc", "--backbone", "small", "--image-size",
         "16", "--steps", "4", "--batch-size", "4", "--schedule", "constant", "--threads", "1",
         "--device", "cpu", "--opt", "proj_hidden_dim=16", "--val-episodes", "2",
         "--input-stage", "gray"],  # a setting beside the defaults, which rerun must carry
        ["build-index", root / "ds", "--encoder", root / "enc", "--out", root / "idx", "--index", "hnsw"],
        ["export", root / "idx", "--out", root / "pol", "--k", "2", "--weighting", "softmax"],
    ]
    for argv in steps:
        with pytest.raises(SystemExit) as e:
            main(["-q"] + [str(a) for a in argv])
        assert e.value.code == 0, argv
    return root


@pytest.mark.parametrize("name", ["ds", "enc", "idx", "pol"])
def test_rerun_reproduces_the_content_hash(pipeline, tmp_path, capsys, name):
    out = tmp_path / "sub" / "new"
    code, stdout, err = run(capsys, "rerun", pipeline / name, "--out", out, "--json")
    assert code == 0, err
    s = json.loads(stdout)
    assert s["same_content"] and s["deterministic_stage"] and not s["changed_inputs"], s
    old = json.loads((pipeline / name / "manifest.json").read_text())
    new = json.loads((out / "manifest.json").read_text())
    assert new["kind"] == old["kind"]
    saved = {"ds": "options", "enc": "config", "idx": "config", "pol": "config"}[name]
    drop = {"out", "checkpoint_every", "dataset", "index"}
    assert {k: v for k, v in new[saved].items() if k not in drop} == \
        {k: v for k, v in old[saved].items() if k not in drop}
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["new"]  # nothing beside --out


def test_rerun_says_so_in_words(pipeline, tmp_path, capsys):
    code, stdout, _ = run(capsys, "rerun", pipeline / "idx", "--out", tmp_path / "idx2", quiet=False)
    assert code == 0
    assert f"remade {pipeline / 'idx'} as {tmp_path / 'idx2'}: content hash" in stdout
    assert "equals the original's (reproduced)" in stdout


def test_a_different_result_is_reported_and_check_fails(pipeline, tmp_path, capsys):
    copy = tmp_path / "idx_copy"
    shutil.copytree(pipeline / "idx", copy)
    emb = np.load(copy / "embeddings.npy")
    np.save(copy / "embeddings.npy", emb + 1)  # not what build-index makes from those inputs
    code, stdout, _ = run(capsys, "rerun", copy, "--out", tmp_path / "a", quiet=False)
    assert code == 0 and "differs from the original's" in stdout
    code, _, err = run(capsys, "rerun", copy, "--out", tmp_path / "b", "--check")
    assert code == EXIT_INTEGRITY and "differs from the original's" in err and "(--check)" in err


def test_refusals(pipeline, tmp_path, capsys):
    (tmp_path / "exists").mkdir()
    code, _, err = run(capsys, "rerun", pipeline / "idx", "--out", tmp_path / "exists")
    assert code == EXIT_EXISTS and "already exists; pass --overwrite" in err
    code, _, err = run(capsys, "rerun", pipeline / "pol", "--out", tmp_path / "exists", "--overwrite")
    assert code == 0 and (tmp_path / "exists" / "manifest.json").is_file()
    code, _, err = run(capsys, "rerun", pipeline / "pol", "--out", pipeline / "pol", "--overwrite")
    assert code == EXIT_USAGE and "is the input" in err
    code, _, err = run(capsys, "rerun", pipeline / "idx", "--out", pipeline / "ds" / "x")
    assert code == EXIT_USAGE and "lies inside the input" in err
    (tmp_path / "plain").mkdir()
    for not_one in (tmp_path / "plain", pipeline / "ep_0.mcap", tmp_path / "nothing"):
        code, _, err = run(capsys, "rerun", not_one, "--out", tmp_path / "o")
        assert code == EXIT_INPUT and str(not_one) in err and len(err.strip().splitlines()) == 1
    (tmp_path / "odd").mkdir()
    (tmp_path / "odd" / "manifest.json").write_text('{"kind": "odd", "format_version": 1}')
    code, _, err = run(capsys, "rerun", tmp_path / "odd", "--out", tmp_path / "o")
    assert code == EXIT_INPUT and "not a holodex artefact that rerun can remake (kind 'odd'" in err
    assert not (tmp_path / "o").exists()


def test_inputs_that_are_gone_are_refused(pipeline, tmp_path, capsys):
    shutil.copytree(pipeline / "ds", tmp_path / "ds")
    code, _, err = run(capsys, "build-index", tmp_path / "ds", "--encoder", pipeline / "enc",
                       "--out", tmp_path / "idx")
    assert code == 0, err
    shutil.rmtree(tmp_path / "ds")
    code, _, err = run(capsys, "rerun", tmp_path / "idx", "--out", tmp_path / "new")
    assert code == EXIT_INPUT and f"its input dataset {tmp_path / 'ds'} no longer exists" in err
    assert not (tmp_path / "new").exists()


def test_sim_recording_and_report_reruns(tmp_path, capsys):
    code, _, err = run(capsys, "sim", "record", "--task", "touch", "--episodes", "1", "--size", "16",
                       "--cameras", "cam_1", "--out", tmp_path / "rec")
    assert code == 0, err
    code, stdout, err = run(capsys, "rerun", tmp_path / "rec", "--out", tmp_path / "rec2", "--json")
    assert code == 0, err
    assert json.loads(stdout)["same_content"]
    assert json.loads((tmp_path / "rec2" / "manifest.json").read_text())["config"] == \
        json.loads((tmp_path / "rec" / "manifest.json").read_text())["config"]

    from tests.reporting.test_report import CELLS, make_sweep

    make_sweep(tmp_path / "sw", CELLS)
    code, _, err = run(capsys, "report", tmp_path / "sw", "--out", tmp_path / "rep")
    assert code == 0, err
    code, stdout, err = run(capsys, "rerun", tmp_path / "rep", "--out", tmp_path / "rep2", "--json")
    assert code == 0, err
    assert json.loads(stdout)["same_content"]
