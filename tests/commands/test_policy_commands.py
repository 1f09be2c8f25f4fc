"""build-index, export and act through the console script: --json, --out, exit codes."""

import json

import numpy as np

from holodex_cli.errors import EXIT_EXISTS, EXIT_INTEGRITY, EXIT_USAGE
from tests.knn.helpers import make_encoder
from tests.synthetic import make_dataset
from tests.commands.cli import run
from tests.thread_counts import _restore_thread_counts  # noqa: F401 (autouse fixture)


def test_build_export_act(tmp_path, capsys):
    ds = make_dataset(tmp_path / "ds", episodes=2, frames=8, skip=2)
    enc = make_encoder(tmp_path / "enc", ds)
    code, out, _ = run(capsys, "build-index", ds.path, "--encoder", enc, "--out", tmp_path / "idx",
                       "--index", "hnsw", "--episodes", "0-1", "--json")
    assert code == 0
    s = json.loads(out)
    assert s["rows"] == 16 and s["index_type"] == "hnsw" and s["k_ahead"] == 2
    code, out, _ = run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol", "--k", "1",
                       "--weighting", "nearest", "--json")
    assert code == 0 and json.loads(out)["options"]["weighting"] == "nearest"
    code, out, _ = run(capsys, "act", tmp_path / "pol", ds.path, "--episodes", "1", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["self_retrieval"]["passed"] and doc["frames"] == 8
    assert len(doc["frames_detail"]) == 8 and len(doc["frames_detail"][0]["action"]) == 16
    code, out, err = run(capsys, "act", tmp_path / "pol", ds.path, "--out", tmp_path / "a.npz",
                         quiet=False)
    assert code == 0 and "self-retrieval passed" in out  # the result on stdout, logs on stderr
    assert np.load(tmp_path / "a.npz")["action"].shape == (16, 16)


def test_errors_are_one_line_with_exit_codes(tmp_path, capsys):
    ds = make_dataset(tmp_path / "ds", episodes=1, frames=6)
    enc = make_encoder(tmp_path / "enc", ds)
    code, _, err = run(capsys, "build-index", ds.path, "--encoder", enc, "--out", tmp_path / "idx",
                       "--camera", "cam_7")
    assert code == EXIT_USAGE and "no camera 'cam_7'" in err and "Traceback" not in err
    code, _, err = run(capsys, "build-index", ds.path, "--encoder", enc, "--out", tmp_path / "idx",
                       "--episodes", "zero")
    assert code == EXIT_USAGE and "--episodes 'zero'" in err
    assert run(capsys, "build-index", ds.path, "--encoder", enc, "--out", tmp_path / "idx")[0] == 0
    code, _, err = run(capsys, "build-index", ds.path, "--encoder", enc, "--out", tmp_path / "idx")
    assert code == EXIT_EXISTS and "--overwrite" in err
    code, _, err = run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol", "--mode", "sideways")
    assert code == EXIT_USAGE and "unknown --mode 'sideways'" in err
    code, _, err = run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol", "--buffer", "-1")
    assert code == EXIT_USAGE and "--buffer must be an integer >= 0, got -1" in err
    code, _, err = run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol", "--target", "command")
    assert code == EXIT_USAGE and "--target command needs the commanded joint targets" in err
    assert "use --target state or auto" in err
    assert not (tmp_path / "pol").exists()
    assert run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol")[0] == 0
    code, _, err = run(capsys, "act", tmp_path / "pol", ds.path / "states.bin")
    assert code == EXIT_USAGE and "holodex ingest" in err
    code, _, err = run(capsys, "act", tmp_path / "pol", ds.path, "--out", tmp_path / "a.txt")
    assert code == EXIT_USAGE and "must end in .npz or .csv" in err
    with open(tmp_path / "pol" / "index" / "index.faiss", "ab") as f:
        f.write(b"\0")
    code, _, err = run(capsys, "act", tmp_path / "pol", ds.path)
    assert code == EXIT_INTEGRITY and "index/index.faiss failed its sha256 check" in err
