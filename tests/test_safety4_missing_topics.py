"""A later recording that lacks a stream the first one has (a camera, the joint states, the
commands) is skipped and reported by name with the reason, the others kept, like every other
unusable episode (issue 11); the first recording still fixes the streams."""

from __future__ import annotations

import json

import pytest

from holodex_cli.cli import main
from holodex_cli.errors import EXIT_INPUT
from holodex_cli.io.dataset import Dataset
from holodex_cli.io.ingest import IngestConfig, ingest
from tests.io.recordings import Cam, Spec, write_recording

CAM_2 = Cam(topic="/cam_2/color/image_raw/compressed")


def run(capsys, *argv):
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
    out = capsys.readouterr()
    return e.value.code, out.out, " ".join(out.err.split())


def test_later_recordings_without_a_camera_or_the_joint_states_are_skipped_and_named(tmp_path, capsys):
    a = write_recording(tmp_path / "a.mcap", Spec(cams=[Cam(), CAM_2], duration=1.0))
    no_cam = write_recording(tmp_path / "no_cam.mcap", Spec(cams=[Cam()], duration=1.0))
    no_state = write_recording(tmp_path / "no_state.mcap", Spec(cams=[Cam(), CAM_2], duration=1.0,
                                                                state_topic="/hand/joint_states"))
    c = write_recording(tmp_path / "c.mcap", Spec(cams=[Cam(), CAM_2], duration=0.6))
    reasons = {
        no_cam: ("no messages on /cam_2/color/image_raw/compressed (camera cam_2), which the first "
                 "recording has; this recording's topics: /joint_states (101 msgs), "
                 "/cam_1/color/image_raw/compressed (11 msgs)"),
        no_state: ("no messages on /joint_states (joint states), which the first recording has; this "
                   "recording's topics: /hand/joint_states (101 msgs), /cam_1/color/image_raw/compressed "
                   "(11 msgs), /cam_2/color/image_raw/compressed (11 msgs)"),
    }
    code, out, err = run(capsys, "ingest", a, no_cam, no_state, c, "--out", tmp_path / "ds")
    assert code == 0 and out.startswith("ingested 2 episodes")
    for path, reason in reasons.items():
        assert f"skipped {path}: {reason}" in err
    ds = Dataset.open(tmp_path / "ds")
    assert [e.name for e in ds.episodes] == ["a", "c"] and ds.cameras == ["cam_1", "cam_2"]
    assert ds.num_frames == 6 + 4 and [e.start for e in ds.episodes] == [0, 6]
    m = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert m["skipped_episodes"] == [{"source": str(p), "reason": r} for p, r in reasons.items()]
    assert [s["status"] for s in m["sources"]] == ["ingested", f"skipped: {reasons[no_cam]}",
                                                   f"skipped: {reasons[no_state]}", "ingested"]
    assert [len(s["files"]) for s in m["sources"]] == [1, 1, 1, 1]  # skipped ones are hashed too
    assert m["counts"]["kept"] == 10


def test_a_later_recording_without_the_command_stream_is_skipped(tmp_path):
    a = write_recording(tmp_path / "a.mcap", Spec(duration=1.0, command_topic="/joint_commands"))
    b = write_recording(tmp_path / "b.mcap", Spec(duration=1.0))
    s = ingest([a, b], tmp_path / "ds", IngestConfig())
    assert s["topics"]["command"] == "/joint_commands" and s["num_episodes"] == 1
    assert [e["source"] for e in s["skipped_episodes"]] == [str(b)]
    assert s["skipped_episodes"][0]["reason"].startswith(
        "no messages on /joint_commands (commands), which the first recording has")
    assert Dataset.open(tmp_path / "ds").commands.shape == (6, 4)


def test_a_first_recording_without_the_named_topic_stays_an_options_error(tmp_path, capsys):
    a = write_recording(tmp_path / "a.mcap", Spec(duration=1.0))
    b = write_recording(tmp_path / "b.mcap", Spec(cams=[CAM_2], duration=1.0))
    code, _, err = run(capsys, "ingest", a, b, "--out", tmp_path / "ds", "--camera-topic", CAM_2.topic)
    assert code == 3 and f"no topic '{CAM_2.topic}' in {a}" in err and not (tmp_path / "ds").exists()
    # every later recording lacking the stream: nothing usable but the first, which is kept
    code, _, err = run(capsys, "ingest", b, a, "--out", tmp_path / "ds")
    assert code == 0 and f"skipped {a}: no messages on {CAM_2.topic} (camera cam_2)" in err
    assert [e.name for e in Dataset.open(tmp_path / "ds").episodes] == ["b"]
    # when the first is unusable too, today's error names both
    short = write_recording(tmp_path / "short.mcap", Spec(cams=[CAM_2], duration=0.2))  # 2 frames: too short for --skip 2
    code, _, err = run(capsys, "ingest", short, a, "--out", tmp_path / "none", "--skip", "2")
    assert code == EXIT_INPUT and "no episode produced frames" in err
    assert f"{a}: no messages on {CAM_2.topic}" in err and not (tmp_path / "none").exists()
