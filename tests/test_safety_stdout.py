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
    assert code == 0 and out.startswith("ingested 1 episode, ") and str(tmp_path / "ds") in out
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
    # -q: no progress or notes, the result line still; --json: exactly one JSON document on stdout
    code, out, err = run(capsys, "-q", "export", tmp_path / "idx", "--out", tmp_path / "pol", "--overwrite")
    assert code == 0 and out.startswith(f"wrote {tmp_path / 'pol'}: vinn policy") and err == ""
    code, out, err = run(capsys, "export", tmp_path / "idx", "--out", tmp_path / "pol", "--overwrite", "--json")
    assert code == 0 and json.loads(out)["type"] == "vinn"


def test_markup_in_paths_and_help_is_shown_literally(tmp_path, capsys):
    rec = write_recording(tmp_path / "ep_0.mcap", Spec(cams=[Cam(rate=10)], duration=1.0))
    code, out, _ = run(capsys, "ingest", rec, "--out", tmp_path / "[red]ds")
    assert code == 0 and "[red]ds" in out
    code, out, _ = run(capsys, "export", "--help")
    assert code == 0 and "s[t*+k] - s_t" in " ".join(out.split())


def test_progress_without_a_terminal_prints_plain_lines(capsys, monkeypatch):
    from holodex_cli.commands import _ui

    monkeypatch.setattr(_ui, "PLAIN_EVERY_S", 0.0)
    with _ui.rich_progress("train byol", total=4, unit="step") as task:
        for _ in range(4):
            task.advance(1, loss=0.5)
    with _ui.rich_progress("ep_0", total=2e6, unit="B") as task:
        task.advance(1e6)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("train byol: 1/4 (25%), ") and " step/s, " in err[0]
    assert "eta " in err[0] and err[0].endswith("loss=0.5")
    assert err[4].startswith("train byol: 4/4 (100%)") and "eta" not in err[4]
    assert err[5].startswith("ep_0: 1.0 MB/2.0 MB (50%), ") and " MB/s" in err[5]
    assert len(err) == 7
    monkeypatch.setattr(_ui, "PLAIN_EVERY_S", 3600.0)
    with _ui.rich_progress("quiet stage", total=10) as task:
        task.advance(10)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("quiet stage: 10/10 (100%)")  # only the final line
