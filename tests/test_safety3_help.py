"""``holodex CMD --help`` at 80 columns: every option name in full, brackets shown literally,
no ``<bool>`` beside a flag, no line wider than the terminal (issue 11)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from holodex_cli.cli import app, main

COMMANDS = [[], ["inspect"], ["ingest"], ["train-encoder"], ["build-index"], ["export"], ["act"],
            ["ablate"], ["report"], ["quickstart"], ["sim"], ["sim", "eval"], ["sim", "record"]]


def _command(path):
    import typer.main

    cmd = typer.main.get_command(app)
    for name in path:
        cmd = cmd.commands[name]
    return cmd


def test_export_help_at_80_columns_shows_the_full_names_and_brackets():
    env = {**os.environ, "COLUMNS": "80"}
    env.pop("TERMINAL_WIDTH", None)
    r = subprocess.run([sys.executable, "-m", "holodex_cli", "export", "--help"], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    flat = " ".join(r.stdout.split())
    assert "--state-weight <float>" in flat and "--candidates <int>" in flat
    assert "current: sum w s[t*+k] - s_t (default); relative: sum w (s[t*+k] - s[t*])." in flat
    assert "\\[" not in r.stdout and "…" not in r.stdout
    assert max(len(line) for line in r.stdout.splitlines()) <= 80


def test_ingest_help_shows_no_bool_beside_flags(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    with pytest.raises(SystemExit) as e:
        main(["ingest", "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and "<bool>" not in out
    for flag in ("--no-depth", "--salvage", "--fail-on-nan", "--overwrite", "--json"):
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(flag + " "))
        assert "<" not in line.split(flag, 1)[1].split("  ")[0]  # the flag takes no value
    assert "--size <int>" in out and "--out <path>" in out


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "holodex")
def test_every_help_fits_80_columns_with_every_option_name_whole(path, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    monkeypatch.delenv("TERMINAL_WIDTH", raising=False)
    with pytest.raises(SystemExit) as e:
        main([*path, "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and out.startswith("Usage: ")
    assert max(len(line) for line in out.splitlines()) <= 80
    assert "…" not in out and "<bool>" not in out and "\\[" not in out
    for param in _command(path).params:
        for name in (*param.opts, *param.secondary_opts):
            if name.startswith("--"):
                assert name in out, f"{name} missing from {' '.join(path)} --help"


def test_wider_terminals_get_wider_help(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    monkeypatch.delenv("TERMINAL_WIDTH", raising=False)
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    lines = capsys.readouterr().out.splitlines()
    assert 80 < max(len(line) for line in lines) <= 120
