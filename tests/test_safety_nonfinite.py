"""Non-finite joint states never reach a dataset (issue 11): dropped and counted, or refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tests.io.recordings as recordings
from holodex_cli.cli import main
from holodex_cli.errors import EXIT_INPUT, InputError
from holodex_cli.io.dataset import CameraSpec, Dataset, DatasetWriter
from holodex_cli.io.ingest import IngestConfig, ingest
from tests.io.recordings import Cam, Spec, write_recording


@pytest.fixture
def huge_states(monkeypatch):
    """State messages 20 and 60 (t = 0.2 s and 0.6 s, on 5 Hz ticks) carry 1e39: finite as
    float64, infinite as the dataset's float32; message 41 (between ticks) does too."""
    orig = recordings._state_messages

    def patched(spec):
        out = orig(spec)
        for k in (20, 41, 60):
            out[k][1]["position"][1] = 1e39
        return out

    monkeypatch.setattr(recordings, "_state_messages", patched)


def test_overflowing_states_are_dropped_and_counted_by_default(tmp_path, huge_states):
    path = write_recording(tmp_path / "a.mcap", Spec(cams=[Cam(rate=10)], duration=1.0))
    summary = ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert np.isfinite(ds.states).all()
    assert summary["dropped_ticks"].get("non-finite state") == 2
    ticks = (ds.timestamps - recordings.T0).tolist()
    assert int(0.2 * recordings.S) not in ticks and int(0.6 * recordings.S) not in ticks
    assert int(0.4 * recordings.S) in ticks  # neighbours of the bad ticks are kept
    m = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert m["dropped_ticks"]["non-finite state"] == 2
    assert ds.episodes[0].stats["dropped"]["non-finite state"] == 2


def test_overflowing_states_are_refused_with_fail_on_nan(tmp_path, huge_states, capsys):
    path = write_recording(tmp_path / "a.mcap", Spec(cams=[Cam(rate=10)], duration=1.0))
    with pytest.raises(InputError, match="state at tick .* is not finite as float32"):
        ingest([path], tmp_path / "ds", IngestConfig(fail_on_nan=True))
    with pytest.raises(SystemExit) as e:
        main(["-q", "ingest", str(path), "--out", str(tmp_path / "ds"), "--fail-on-nan"])
    err = capsys.readouterr().err
    assert e.value.code == EXIT_INPUT and "without --fail-on-nan such ticks are dropped" in err
    assert not (tmp_path / "ds").exists()


def test_nan_messages_dropped_by_default_and_refused_with_fail_on_nan(tmp_path, capsys):
    path = write_recording(tmp_path / "a.mcap", Spec(duration=1.0, nan_at=(20, 40)))
    with pytest.raises(SystemExit) as e:
        main(["-q", "ingest", str(path), "--out", str(tmp_path / "ds"), "--json"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and json.loads(out)["counts"]["nonfinite_states"] == 2
    assert np.isfinite(Dataset.open(tmp_path / "ds").states).all()
    with pytest.raises(SystemExit) as e:
        main(["-q", "ingest", str(path), "--out", str(tmp_path / "ds2"), "--fail-on-nan"])
    assert e.value.code == EXIT_INPUT and "non-finite joint positions" in capsys.readouterr().err


def test_the_dataset_writer_refuses_non_finite_rows(tmp_path):
    spec = CameraSpec(name="c", topic="/c", height=4, width=4, source_height=4, source_width=4)
    w = DatasetWriter(tmp_path, [spec], ["a", "b"], skip=1, hz=5.0)
    w.begin_episode("e", source="src.mcap")
    img = np.zeros((2, 4, 4, 3), np.uint8)
    for bad in (np.nan, np.inf, 1e39):
        with pytest.raises(InputError, match="non-finite joint states .* would be stored"):
            w.append(images={"c": img}, states=np.array([[0.0, 1.0], [bad, 0.0]]),
                     timestamps=np.arange(2), tick_index=np.arange(2))


def test_repeated_joint_names_skip_the_episode_naming_the_fault(tmp_path):
    ok = write_recording(tmp_path / "a.mcap", Spec(duration=1.0))
    dup = write_recording(tmp_path / "b.mcap", Spec(duration=1.0, joints=["j0", "j1", "j1", "j2"]))
    s = ingest([dup, ok], tmp_path / "ds", IngestConfig())
    assert s["num_episodes"] == 1 and Dataset.open(tmp_path / "ds").joint_names == recordings.JOINTS
    assert s["skipped_episodes"] == [{"source": str(dup), "reason": "/joint_states names the joint(s) j1 "
                                      "more than once; one of each would be lost (fix the publisher's names)"}]
    with pytest.raises(InputError, match="j1 more than once"):
        ingest([dup], tmp_path / "ds2", IngestConfig())
