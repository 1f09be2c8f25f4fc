"""Video streams ingested frame-exactly: CompressedVideo in MCAP and MP4/MKV beside a recording.

Every frame carries its number (tests/io/videos.py); each 5 Hz tick must take the latest frame
at or before it, as for image topics.
"""

import json

import numpy as np
import pytest

pytest.importorskip("av")

from holodex_cli.io.dataset import Dataset  # noqa: E402
from holodex_cli.io.ingest import IngestConfig, ingest  # noqa: E402
from holodex_cli.io.inspect import inspect_path  # noqa: E402
from holodex_cli.io.video_config import VideoConfig  # noqa: E402
from tests.io.recordings import S, T0, Spec, frame_number, run_cli, write_recording  # noqa: E402
from tests.io.videos import VideoCam, beside, encode, expected, write_video_file, write_video_recording  # noqa: E402


def frames_of(ds, camera="cam_1"):
    return [frame_number(im) for im in ds.images(camera)]



@pytest.fixture
def decoded_apart(monkeypatch):
    """The names of the streams that decode in threads of their own (run_ahead), as they start."""
    from holodex_cli.io import video_recording

    names = []
    real = video_recording.run_ahead
    monkeypatch.setattr(video_recording, "run_ahead",
                        lambda make, **kw: names.append(kw["name"]) or real(make, **kw))
    return names


@pytest.mark.parametrize("flavour,codec,bframes", [("foxglove", "h264", 0), ("json", "h264", 0),
                                                   ("foxglove", "h265", 0), ("foxglove", "av1", 0)])
def test_compressed_video_ticks_take_the_right_frame(tmp_path, decoded_apart, flavour, codec, bframes):
    cams = [VideoCam("/cam_1/video", codec=codec, flavour=flavour, gop=12, bframes=bframes),
            VideoCam("/cam_2/video", rate=7, times=[0.03 + i / 7 for i in range(21)], flavour=flavour)]
    spec = Spec(cams=[], duration=3.0)
    path = write_video_recording(tmp_path / "ep.mcap", spec, cams)
    ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert sorted(decoded_apart) == ["decode /cam_1/video", "decode /cam_2/video"]  # side by side
    ticks = T0 + int(0.03 * S) + np.arange(15) * int(0.2 * S)  # from cam_2's first frame
    assert ds.timestamps.tolist() == ticks.tolist()
    assert frames_of(ds, "cam_1") == expected(cams[0].frame_times(3.0), ticks)
    assert frames_of(ds, "cam_2") == expected(cams[1].frame_times(3.0), ticks)
    assert ds.camera("cam_1").source_height == 48 and ds.images("cam_1")[0, 0, 0, 2] > 190  # RGB
    report = json.loads(ds.episodes[0].metadata["holodex.video"]["/cam_1/video"])
    assert report["codec"] == codec and report["time"] == "message timestamp"


def test_compressed_video_of_a_reader_without_concurrent_reads_decodes_in_one_reader(
        tmp_path, monkeypatch, decoded_apart):
    """A reader that shares one handle between ``messages`` calls (a bag's) is read by one
    thread: its CompressedVideo streams decode there, one after another, as exactly."""
    from holodex_cli.io.mcap_source import McapRecording

    monkeypatch.setattr(McapRecording, "concurrent_reads", property(lambda self: False))
    cams = [VideoCam("/cam_1/video", gop=12), VideoCam("/cam_2/video", gop=5, rate=10)]
    path = write_video_recording(tmp_path / "ep.mcap", Spec(cams=[], duration=3.0), cams)
    ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert decoded_apart == []
    for cam in cams:
        name = cam.topic.split("/")[1]
        assert frames_of(ds, name) == expected(cam.frame_times(3.0), ds.timestamps), name


def test_only_the_frames_kept_ticks_need_are_decoded():
    """Decoding restarts at the keyframe before each wanted frame and stops at it."""
    from holodex_cli.io.video_codec import frame_flags, open_decoder
    from holodex_cli.io.video_decode import GopDecoder, Packet

    packets = encode(VideoCam(gop=10), 1.5)  # 46 frames, keyframes at 0, 10, 20, ...
    dec = GopDecoder(open_decoder("h264"), {3, 25, 26})
    got = []
    for n, _, data, _ in packets:
        got += dec.push(Packet(n, data, *frame_flags(data, "h264")))
    got += dec.flush()
    assert sorted(k for k, _ in got) == [3, 25, 26]
    assert [frame_number(f.to_ndarray(format="rgb24")) for _, f in sorted(got, key=lambda g: g[0])] == [3, 25, 26]
    assert dec.decoded == 4 + 7 and dec.skipped == len(packets) - 11  # frames 0-3 and 20-26 only


@pytest.mark.parametrize("bframes", [0, 2])
def test_h264_access_unit_flags_in_one_pass(bframes):
    """Keyframes as the encoder marks them; B slices found exactly when the encoder makes them;
    a disposable access unit (no frame references it) is never a keyframe."""
    from holodex_cli.io.video_codec import frame_flags, h264_flags, h264_has_b_slice

    packets = encode(VideoCam(gop=10, bframes=bframes), 1.5)
    flags = [h264_flags(data) for _, _, data, _ in packets]
    assert [k for k, _, _ in flags] == [key for _, _, _, key in packets]
    assert [f[:2] for f in flags] == [frame_flags(data, "h264") for _, _, data, _ in packets]
    assert [f[2] for f in flags] == [h264_has_b_slice(data) for _, _, data, _ in packets]
    assert any(b for _, _, b in flags) == (bframes > 0)
    assert not any(k and d for k, d, _ in flags)
    assert not any(h264_flags(bad) != (False, False, False) for bad in (b"", b"\x00\x00\x01", b"\x00\x00\x01\x41"))


@pytest.mark.parametrize("suffix,bframes", [(".mp4", 0), (".mp4", 3), (".mkv", 2)])
def test_video_beside_the_recording_frame_exact(tmp_path, suffix, bframes):
    """A folder named after the recording with <topic with dots>.mp4; time = recording start + pts."""
    spec = Spec(cams=[], duration=3.0)
    path = write_recording(tmp_path / "ep.mcap", spec)
    cam = VideoCam("/cam_1/color/image_raw", bframes=bframes, gop=15)
    write_video_file(beside(path, cam.topic).with_suffix(suffix), cam, 3.0)
    ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert ds.num_frames == 16 and ds.camera("cam_1").topic == "/cam_1/color/image_raw"
    assert frames_of(ds) == expected(cam.frame_times(3.0), ds.timestamps) == list(range(0, 91, 6))
    ep = ds.episodes[0]
    report = json.loads(ep.metadata["holodex.video"]["/cam_1/color/image_raw"])
    assert report["offset_rule"] == "recording start" and report["offset_ns"] == T0
    assert "duration_mismatch" not in report
    files = json.loads((tmp_path / "ds" / "manifest.json").read_text())["sources"][0]["files"]
    assert [f["path"].rsplit("/", 1)[-1] for f in files] == ["ep.mcap", "cam_1.color.image_raw" + suffix]


@pytest.mark.parametrize("threads", [0, 2])
def test_several_videos_beside_the_recording_decode_side_by_side_frame_exact(tmp_path, decoded_apart,
                                                                            threads):
    """Three files, each decoded in a thread of its own (run_ahead): every camera's ticks take
    their own frames, whatever the B-frames, key interval and frame rate of each file."""
    path = write_recording(tmp_path / "ep.mcap", Spec(cams=[], duration=3.0))
    cams = [VideoCam("/cam_1/color/image_raw", bframes=0, gop=15),
            VideoCam("/cam_2/color/image_raw", bframes=3, gop=10),
            VideoCam("/cam_3/color/image_raw", bframes=2, gop=7, rate=25.0)]
    for cam in cams:
        write_video_file(beside(path, cam.topic).with_suffix(".mp4"), cam, 3.0)
    ingest([path], tmp_path / "ds", IngestConfig(video=VideoConfig(threads=threads)))
    ds = Dataset.open(tmp_path / "ds")
    assert sorted(decoded_apart) == [f"decode {c.topic}" for c in cams]
    assert ds.num_frames == 16
    for cam in cams:
        name = cam.topic.split("/")[1]
        assert frames_of(ds, name) == expected(cam.frame_times(3.0), ds.timestamps), name


def test_offset_rules_metadata_then_explicit(tmp_path, capsys):
    """The file's base-stamp tag wins over the recording start; --video-offset over both."""
    spec = Spec(cams=[], duration=3.0)
    path = write_recording(tmp_path / "ep.mcap", spec)
    cam = VideoCam("/cam_1/color/image_raw", times=[i / 30 for i in range(80)])
    video = write_video_file(tmp_path / "v.mkv", cam, 3.0, metadata={"base_stamp": str(T0 + int(0.5 * S))})
    ingest([path], tmp_path / "ds", IngestConfig(video=VideoConfig(files={"cam_1": str(video)})))
    ds = Dataset.open(tmp_path / "ds")
    shifted = [t + 0.5 for t in cam.frame_times(3.0)]
    assert ds.timestamps[0] == T0 + int(0.5 * S)  # the video starts later: so does the timeline
    assert frames_of(ds) == expected(shifted, ds.timestamps)
    code, out, _ = run_cli(["ingest", str(path), "-o", str(tmp_path / "ds2"), "--video", f"cam_1={video}",
                            "--video-offset", "+0.25"], capsys)
    assert code == 0
    ds2 = Dataset.open(tmp_path / "ds2")
    assert frames_of(ds2) == expected([t + 0.25 for t in cam.frame_times(3.0)], ds2.timestamps)
    code, out, _ = run_cli(["inspect", str(tmp_path / "ds2")], capsys)
    assert "frame time = pts + offset from `video_offset`" in out
    report = inspect_path(tmp_path / "ds")["episode_list"][0]["video"]["/cam_1"]
    assert report["offset_rule"] == "metadata (base_stamp)"


def test_duration_disagreeing_with_the_recording_is_reported(tmp_path, caplog, capsys):
    spec = Spec(cams=[], duration=3.0)
    path = write_recording(tmp_path / "ep.mcap", spec)
    cam = VideoCam("/cam_1/color/image_raw", times=[i / 30 for i in range(45)])  # 1.5 s
    write_video_file(beside(path, cam.topic), cam, 1.5)
    ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert frames_of(ds) == expected(cam.frame_times(1.5), ds.timestamps)
    assert "video lasts 1.500 s, the recording 3.000 s" in caplog.text
    code, out, _ = run_cli(["inspect", str(tmp_path / "ds")], capsys)
    assert "duration mismatch" in out and "recording start" in out
    rec = inspect_path(path)
    assert rec["video"]["/cam_1/color/image_raw"]["duration_mismatch"].startswith("video lasts 1.500 s")
    assert any(t["topic"] == "/cam_1/color/image_raw" and t["image"]["width"] == 64 for t in rec["topics"])
