"""Damaged or unusual videos: one clear line naming the file (non-zero exit), or a reported,
salvaged result whose frames are still exact."""

import json
import sys

import numpy as np
import pytest

pytest.importorskip("av")

from holodex_cli.errors import EXIT_INPUT, EXIT_LOSSY, EXIT_USAGE, InputError  # noqa: E402
from holodex_cli.io.dataset import Dataset  # noqa: E402
from holodex_cli.io.ingest import IngestConfig, ingest  # noqa: E402
from tests.io.recordings import Spec, write_recording  # noqa: E402
from tests.io.test_video_ingest import decoded_apart, frames_of, run_cli  # noqa: E402,F401 (a fixture)
from tests.io.videos import VideoCam, beside, expected, write_video_file, write_video_recording  # noqa: E402

TOPIC = "/cam_1/color/image_raw"


def _recording_with_video(tmp_path, cam, suffix=".mp4", duration=3.0):
    path = write_recording(tmp_path / "ep.mcap", Spec(cams=[], duration=duration))
    video = write_video_file(beside(path, TOPIC).with_suffix(suffix), cam, duration)
    return path, video


def _cut(video, fraction=0.5):
    data = video.read_bytes()
    video.write_bytes(data[:int(len(data) * fraction)])


def test_truncated_mp4_is_one_clear_error(tmp_path, capsys):
    path, video = _recording_with_video(tmp_path, VideoCam(TOPIC))
    _cut(video)  # the index (moov) was at the end: gone
    code, _, err = run_cli(["ingest", str(path), "-o", str(tmp_path / "ds")], capsys)
    assert code == EXIT_INPUT
    assert err.count("error") == 1 and str(video) in err and "cannot open video" in err
    assert not (tmp_path / "ds").exists()


def test_truncated_mkv_needs_salvage_and_keeps_its_frames(tmp_path, capsys):
    cam = VideoCam(TOPIC, gop=10)
    path, video = _recording_with_video(tmp_path, cam, ".mkv")
    _cut(video, 0.6)
    code, _, err = run_cli(["ingest", str(path), "-o", str(tmp_path / "ds")], capsys)
    assert code == EXIT_INPUT and str(video) in err and "--salvage" in err
    code, _, err = run_cli(["ingest", str(path), "-o", str(tmp_path / "ds"), "--salvage"], capsys)
    assert code == EXIT_LOSSY and "truncated" in err
    ds = Dataset.open(tmp_path / "ds")
    assert 3 <= ds.num_frames < 15  # the timeline ends with the readable frames
    assert frames_of(ds) == expected(cam.frame_times(3.0), ds.timestamps)
    report = json.loads(ds.episodes[0].metadata["holodex.video"][TOPIC])
    assert "truncated" in report and "duration_mismatch" in report


def test_compressed_video_without_a_keyframe_at_the_start_drops_those_ticks(tmp_path, caplog):
    cam = VideoCam("/cam_1/video", gop=10, drop_first=3)  # frames 3-9 precede the first keyframe
    path = write_video_recording(tmp_path / "ep.mcap", Spec(cams=[], duration=3.0), [cam])
    summary = ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    times = [t for t in cam.frame_times(3.0)][3:]
    got = frames_of(ds)
    want = [n + 3 for n in expected(times, ds.timestamps)]
    assert got == want and min(got) >= 10  # ticks at 0.1 s and 0.3 s used frames 3 and 9
    assert summary["dropped_ticks"] == {"corrupt image:cam_1": 2}
    assert "precedes the stream's first keyframe" in caplog.text


def test_variable_frame_rate_frames_by_their_pts(tmp_path):
    rng = np.random.default_rng(3)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.015, 0.09, 80))])
    times = [float(t) for t in times[times <= 3.0]]
    cam = VideoCam(TOPIC, times=times, gop=8, bframes=2)
    path, _ = _recording_with_video(tmp_path, cam)
    ingest([path], tmp_path / "ds", IngestConfig(tolerance=0.2))
    ds = Dataset.open(tmp_path / "ds")
    assert frames_of(ds) == expected(times, ds.timestamps) and ds.num_frames >= 10
    report = json.loads(ds.episodes[0].metadata["holodex.video"][TOPIC])
    assert report["variable_frame_rate"] is True


def test_missing_video_file_names_it(tmp_path, capsys):
    path = write_recording(tmp_path / "ep.mcap", Spec(cams=[], duration=1.0))
    code, _, err = run_cli(["ingest", str(path), "-o", str(tmp_path / "ds"), "--video",
                            f"cam_1={tmp_path / 'nope.mp4'}"], capsys)
    assert code == EXIT_INPUT and f"{tmp_path / 'nope.mp4'}: no such video file" in err
    other = write_recording(tmp_path / "b.mcap", Spec(cams=[], duration=1.0))
    code, _, err = run_cli(["ingest", str(path), str(other), "-o", str(tmp_path / "ds"),
                            "--video", "cam_1=x.mp4"], capsys)
    assert code == EXIT_USAGE and "needs a single recording" in err


def test_video_needs_the_extra(tmp_path, monkeypatch):
    path = write_video_recording(tmp_path / "ep.mcap", Spec(cams=[], duration=1.0), [VideoCam("/cam_1/video")])
    monkeypatch.setitem(sys.modules, "av", None)  # as if PyAV were not installed
    with pytest.raises(InputError, match=r"holodex-vinn\[video\]"):
        ingest([path], tmp_path / "ds", IngestConfig())


@pytest.mark.parametrize("clean_cams", [0, 1])  # 1: decoded side by side, raised in its thread
def test_compressed_video_with_b_frames_is_one_clear_error(tmp_path, capsys, decoded_apart, clean_cams):
    cams = [VideoCam("/cam_1/video", gop=10, bframes=2)] + \
        [VideoCam(f"/cam_{i + 2}/video", gop=10) for i in range(clean_cams)]
    path = write_video_recording(tmp_path / "ep.mcap", Spec(cams=[], duration=2.0), cams)
    code, _, err = run_cli(["ingest", str(path), "-o", str(tmp_path / "ds")], capsys)
    assert code == EXIT_INPUT and str(path) in err and "holds a B-frame" in err and "bframes=0" in err
    assert "Traceback" not in err and not (tmp_path / "ds").exists()
    assert len(decoded_apart) == (2 if clean_cams else 0)
