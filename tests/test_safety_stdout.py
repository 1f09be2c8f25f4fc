"""Result summaries go to stdout, logs and progress to stderr; --json is the only stdout (issue 11)."""

from __future__ import annotations

import json

import pytest

from holodex_cli.cli import main
from tests.io.recordings import Cam, Spec, write_recording


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_every_stage_prints_its_summary_on_stdout(tmp_path, capsys):
    rec = write_recording(tmp_path / "ep_0.mcap", Spec(cams=[Cam(rate=10)], duration=2.0))
    code, out, err = run(capsys, "ingest", rec, "--out", tmp_path / "ds")
    assert code == 0 and out.startswith("ingested 1 episode(s), ") and str(tmp_path / "ds") in out
    code, out, err = run(capsys, "train-encoder", tmp_path / "ds", "--out", tmp_path / "enc",
                         "--backbone", "small", "--image-size", "32", "--steps", "2",
                         "--batch-size", "4", "--val-episodes", "none", "--checkpoint-every", "0")
    assert code == 0 and out.startswith(f"wrote {tmp_path / 'enc'}: byol small, 2 steps")
    assert out.count("\n") == 1  # one line, not wrapped at 80 columns
    code, out, err = run(capsys, "build-index", tmp_path / "ds", "--encoder", tmp_path / "enc",
                         "--out", tmp_path / "idx")
    assert code == 0 and out.startswith(f"wrote {tmp_path / 'idx'}: ")
    code, out, err = run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol")
    assert code == 0 and out.startswith(f"wrote {tmp_path / 'pol'}: vinn policy")
    # -q: nothing but errors; --json: exactly one JSON document on stdout
    code, out, err = run(capsys, "-q", "export", tmp_path / "idx", "--out", tmp_path / "pol", "--overwrite")
    assert code == 0 and out == "" and err == ""
    code, out, err = run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol", "--overwrite", "--json")
    assert code == 0 and json.loads(out)["type"] == "vinn"


def test_markup_in_paths_and_help_is_shown_literally(tmp_path, capsys):
    rec = write_recording(tmp_path / "ep_0.mcap", Spec(cams=[Cam(rate=10)], duration=1.0))
    code, out, _ = run(capsys, "ingest", rec, "--out", tmp_path / "[red]ds")
    assert code == 0 and "[red]ds" in out
    code, out, _ = run(capsys, "export", "--help")
    assert code == 0 and "s[t*+k] - s_t" in " ".join(out.split())
