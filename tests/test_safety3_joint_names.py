"""A joint state topic with no usable sample names the real fault ("15 names for 16 positions",
"non-finite positions"), not just "no valid joint states" (issue 11)."""

from __future__ import annotations

import pytest

import tests.io.recordings as recordings
from holodex_cli.cli import main
from holodex_cli.errors import EXIT_INPUT, InputError
from holodex_cli.io.ingest import IngestConfig, ingest
from tests.io.recordings import Spec, write_recording

JOINTS_16 = [f"joint_{i}" for i in range(16)]


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def short_names(monkeypatch):
    """From now on every state message written lists one name fewer than it has positions."""
    orig = recordings._state_messages

    def patched(spec):
        out = orig(spec)
        for _, msg in out:
            msg["name"] = msg["name"][:-1]
        return out

    monkeypatch.setattr(recordings, "_state_messages", patched)


@pytest.fixture
def names_short_of_positions(monkeypatch):
    short_names(monkeypatch)


def test_fewer_names_than_positions_is_named_as_the_fault(tmp_path, capsys, names_short_of_positions):
    bad = write_recording(tmp_path / "b.mcap", Spec(duration=1.0, joints=JOINTS_16))
    reason = "/joint_states has no usable joint state: 101 of 101 messages have 15 names for 16 positions"
    code, out, err = run(capsys, "ingest", bad, "--out", tmp_path / "ds")
    assert code == EXIT_INPUT and "15 names for 16 positions" in " ".join(err.split())
    assert "no valid joint states" not in err and not (tmp_path / "ds").exists()
    with pytest.raises(InputError, match=r"no episode produced frames \(.*b\.mcap: " + reason):
        ingest([bad], tmp_path / "ds", IngestConfig())


def test_fewer_names_than_positions_skips_only_that_episode(tmp_path, monkeypatch):
    ok = write_recording(tmp_path / "a.mcap", Spec(duration=1.0, joints=JOINTS_16))
    short_names(monkeypatch)
    bad = write_recording(tmp_path / "b.mcap", Spec(duration=1.0, joints=JOINTS_16))
    s = ingest([bad, ok], tmp_path / "ds", IngestConfig())
    assert s["num_episodes"] == 1 and s["skipped_episodes"] == [{"source": str(bad), "reason": (
        "/joint_states has no usable joint state: 101 of 101 messages have 15 names for 16 positions")}]


def test_all_non_finite_states_are_named_as_the_fault(tmp_path, capsys):
    nan = write_recording(tmp_path / "n.mcap", Spec(duration=1.0, nan_at=tuple(range(200))))
    code, out, err = run(capsys, "ingest", nan, "--out", tmp_path / "ds")
    assert code == EXIT_INPUT and not (tmp_path / "ds").exists()
    assert ("/joint_states has no usable joint state: 101 of 101 messages have non-finite positions "
            "(NaN/inf)") in " ".join(err.split())
