"""inspect and ingest through the console script: --json, one-line errors, exit codes."""

import json
import subprocess
import sys

import pytest

from holodex_cli.errors import EXIT_EXISTS, EXIT_INPUT, EXIT_LOSSY, EXIT_USAGE
from holodex_cli.io.dataset import Dataset
from tests.io.recordings import Cam, Spec, truncate, write_recording
from tests.commands.cli import run


@pytest.fixture
def recording(tmp_path):
    spec = Spec(cams=[Cam(), Cam("/cam_1/depth/image_raw", "16UC1")], duration=1.0, command_topic="/joint_command")
    return write_recording(tmp_path / "ep_0.mcap", spec)


def test_ingest_json_then_inspect_dataset(tmp_path, capsys, recording):
    code, out, _ = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--camera-topic",
                       "/cam_1/color/image_raw/compressed=front", "--depth", "/cam_1/depth/image_raw=front",
                       "--crop", "front=0,0,24,24", "--size", "16", "--skip", "2", "--json")
    assert code == 0
    summary = json.loads(out)
    assert summary["num_frames"] == 6 and summary["topics"]["cameras"] == {"front": "/cam_1/color/image_raw/compressed"}
    code, out, _ = run(capsys, "inspect", tmp_path / "ds", "--json")
    assert code == 0
    d = json.loads(out)
    assert (d["kind"], d["episodes"], d["frames"], d["k"], d["state_dim"]) == ("dataset", 1, 6, 2, 4)
    assert d["image_size"] == [16, 16] and d["cameras"][0]["crop"] == [0, 0, 24, 24] and d["cameras"][0]["depth"]
    assert d["joint_names"] == ["joint_0", "joint_1", "joint_2", "joint_3"] and d["has_commands"]
    assert d["size_on_disk"] > 0 and "command" in d["provenance"]
    code, out, err = run(capsys, "inspect", tmp_path / "ds", quiet=False)
    assert code == 0 and "episodes 1, frames 6" in out and "camera front: 16x16" in out


def test_inspect_recording(tmp_path, capsys, recording):
    code, out, _ = run(capsys, "inspect", recording, "--json")
    assert code == 0
    r = json.loads(out)
    topics = {t["topic"]: t for t in r["topics"]}
    assert topics["/cam_1/color/image_raw/compressed"]["image"] == {"encoding": "jpeg", "height": 24, "width": 32}
    assert topics["/cam_1/depth/image_raw"]["image"]["encoding"] == "16UC1"
    assert topics["/joint_states"]["count"] == 101 and topics["/joint_states"]["rate_hz"] == 100.0
    assert topics["/joint_states"]["joints"] == ["joint_0", "joint_1", "joint_2", "joint_3"]
    assert r["duration_s"] == 1.0 and r["truncated"] is None
    code, out, _ = run(capsys, "inspect", truncate(recording, 0.5))
    assert code == 0 and "truncated or corrupt after" in out


def test_errors_are_one_line_with_exit_codes(tmp_path, capsys, recording):
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--state", "/nope")
    assert code == EXIT_USAGE and "no topic '/nope'" in err and "/joint_command" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 3  # one line, soft-wrapped at most
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--crop", "1,2,3")
    assert code == EXIT_USAGE and "must be x,y,w,h" in err
    assert run(capsys, "ingest", recording, "--out", tmp_path / "ds")[0] == 0
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "ds")
    assert code == EXIT_EXISTS and "--overwrite" in err
    assert run(capsys, "ingest", recording, "--out", tmp_path / "ds", "--overwrite")[0] == 0
    code, _, err = run(capsys, "ingest", tmp_path / "missing.mcap", "--out", tmp_path / "x")
    assert code == EXIT_INPUT and "missing.mcap: no such file or directory" in err


def test_salvage_exits_lossy_with_json(tmp_path, capsys, recording):
    cut = truncate(write_recording(tmp_path / "long.mcap", Spec(duration=3.0), chunk_size=4096), 0.5)
    code, _, err = run(capsys, "ingest", cut, "--out", tmp_path / "ds")
    assert code == EXIT_INPUT and "pass --salvage" in err and not (tmp_path / "ds").exists()
    code, out, err = run(capsys, "ingest", cut, "--out", tmp_path / "ds", "--salvage", "--json")
    assert code == EXIT_LOSSY and "truncated" in err
    assert json.loads(out)["truncated"] == [str(cut)] and (tmp_path / "ds" / "manifest.json").exists()


def test_console_script_process(tmp_path):
    p = tmp_path / "talker.mcap"
    write_recording(p, Spec(cams=[], duration=0.3))
    r = subprocess.run([sys.executable, "-m", "holodex_cli", "ingest", str(p), "--out", str(tmp_path / "ds")],
                       capture_output=True, text=True)
    assert r.returncode == EXIT_INPUT and r.stdout == ""
    assert "error:" in r.stderr and "no camera images" in r.stderr and "Traceback" not in r.stderr


def test_the_old_camera_spelling_still_names_a_topic_and_says_it_is_deprecated(tmp_path, capsys, recording):
    topic = "/cam_1/color/image_raw/compressed"
    code, out, err = run(capsys, "ingest", recording, "--out", tmp_path / "old", "--camera",
                         f"{topic}=front", "--no-depth", "--json", quiet=False)
    assert code == 0, err
    assert json.loads(out)["topics"]["cameras"] == {"front": topic}
    assert "ingest --camera TOPIC is deprecated" in err and "use --camera-topic TOPIC[=NAME]" in err
    code, _, err = run(capsys, "ingest", recording, "--out", tmp_path / "new", "--camera-topic",
                       f"{topic}=front", "--no-depth", quiet=False)
    assert code == 0 and "deprecated" not in err
    assert Dataset.open(tmp_path / "old").cameras == Dataset.open(tmp_path / "new").cameras == ["front"]


def test_inspect_keeps_topic_names_whole_and_its_own_metadata_out_of_the_list(tmp_path, capsys,
                                                                             monkeypatch):
    """At 80 columns a long topic name is printed whole on its row (not folded mid-word), and
    the recording's metadata list leaves out holodex.video (shown as "video ..." lines)."""
    from holodex_cli.commands import _ui
    from rich.console import Console

    long_topic = "/robot_left/camera_front_wrist/color/image_rect_raw/compressed"
    rec = write_recording(tmp_path / "ep.mcap", Spec(
        cams=[Cam(topic=long_topic)], state_topic="/allegro_hand/commanded_joint_states_filtered",
        metadata={"holodex.video": {}, "site": {"lab": "b12"}}))
    monkeypatch.setattr(_ui, "out_console", Console(width=80))
    code, out, _ = run(capsys, "inspect", rec)
    assert code == 0
    rows = {line.split()[0]: line for line in out.splitlines() if line.startswith("/")}
    assert long_topic in rows and "/allegro_hand/commanded_joint_states_filtered" in rows
    assert "sensor_msgs/msg/CompressedImage" in rows[long_topic].split()
    assert "metadata: site" in out and "holodex.video" not in out
