"""End-to-end ingest on code-built recordings with known content (see tests/io/recordings.py)."""

import json

import numpy as np
import pytest

from holodex_cli.artifacts import sha256_file
from holodex_cli.errors import InputError, LossyResult, OutputExistsError, UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.io.ingest import IngestConfig, ingest
from tests.io.recordings import (DEPTH_BASE_MM, JOINTS, T0, Cam, Spec, frame_number, frame_times,
                                 grey_frame_number, joint_value, truncate, write_recording)

S = 1_000_000_000


def expected_frames(spec, cam, ticks):
    """Frame number of the latest frame at or before each tick (what ingest must pick)."""
    ft = frame_times(spec, cam)
    times = np.array([t for _, t in ft])
    return [ft[i][0] for i in np.searchsorted(times, ticks, side="right") - 1]


def expected_states(ticks):
    t = (np.asarray(ticks) - T0) / S
    return np.stack([joint_value(j, t) for j in range(len(JOINTS))], axis=1)


def test_alignment_is_exact(tmp_path):
    spec = Spec(cams=[Cam("/cam_1/color/image_raw/compressed", "jpeg", rate=10),
                      Cam("/cam_2/color/image_raw", "rgb8", rate=7, phase=0.05),
                      Cam("/cam_1/depth/image_raw", "16UC1", rate=15)],
                duration=3.0, command_topic="/joint_commands", latency_ns=3_000_000,
                metadata={"holodex.sim": {"task": "spin", "seed": "7", "success": "true"}})
    path = write_recording(tmp_path / "ep.mcap", spec)
    summary = ingest([path], tmp_path / "ds", IngestConfig(skip=2))
    ds = Dataset.open(tmp_path / "ds")
    ticks = T0 + int(0.05 * S) + np.arange(15) * int(0.2 * S)  # from the latest start (cam_2) to its end
    assert ds.num_frames == 15 and summary["num_frames"] == 15
    assert ds.timestamps.tolist() == ticks.tolist() and ds.tick_index.tolist() == list(range(15))
    assert [frame_number(im) for im in ds.images("cam_1")] == expected_frames(spec, spec.cams[0], ticks)
    assert [frame_number(im) for im in ds.images("cam_2")] == expected_frames(spec, spec.cams[1], ticks)
    depth = ds.depth("cam_1")
    assert depth.dtype == np.uint16
    assert (depth[:, 0, 0] - DEPTH_BASE_MM).tolist() == expected_frames(spec, spec.cams[2], ticks)
    np.testing.assert_allclose(ds.states, expected_states(ticks), atol=1e-6)
    np.testing.assert_allclose(ds.commands, expected_states(ticks) + 0.5, atol=1e-6)  # held: 100 Hz grid
    assert ds.joint_names == JOINTS and ds.skip == 2
    assert ds.next_indices().tolist() == [min(i + 2, 14) for i in range(15)]
    spec_1 = ds.camera("cam_1")
    assert (spec_1.depth_topic, spec_1.encoding, spec_1.channel_order) == ("/cam_1/depth/image_raw", "jpeg", "RGB")
    assert (spec_1.source_height, spec_1.source_width, spec_1.crop) == (24, 32, None)
    assert ds.images("cam_1")[0, 0, 0, 2] > 190  # blue stays blue: RGB order
    ep = ds.episodes[0]
    assert ep.metadata == {"holodex.sim": {"task": "spin", "seed": "7", "success": "true"}}
    assert ep.sha256 == sha256_file(path) and ep.source == str(path)
    assert ep.stats["time_source"]["/cam_1/color/image_raw/compressed"] == "header.stamp"
    assert ep.stats["frame_age_ms"]["image:cam_1"]["max"] < 100
    m = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert m["topics"] == {"cameras": {"cam_1": "/cam_1/color/image_raw/compressed", "cam_2": "/cam_2/color/image_raw"},
                           "depth": {"cam_1": "/cam_1/depth/image_raw"}, "state": "/joint_states",
                           "command": "/joint_commands"}
    assert m["sources"][0]["files"][0]["sha256"] == ep.sha256
    assert m["options"]["skip"] == 2 and m["rates_hz"]["/joint_states"] == 100.0
    assert m["counts"]["messages"]["/joint_states"] == 301 and "provenance" in m


def test_nearest_state_sync(tmp_path):
    spec = Spec(duration=1.0, state_rate=30)  # ticks fall between state samples
    ingest([write_recording(tmp_path / "a.mcap", spec)], tmp_path / "ds", IngestConfig(state_sync="nearest"))
    ds = Dataset.open(tmp_path / "ds")
    samples = T0 + np.round(np.arange(31) / 30 * S).astype(np.int64)
    nearest = samples[np.abs(ds.timestamps[:, None] - samples[None]).argmin(axis=1)]
    np.testing.assert_allclose(ds.states, expected_states(nearest), atol=1e-6)
    ingest([tmp_path / "a.mcap"], tmp_path / "lin", IngestConfig())
    np.testing.assert_allclose(Dataset.open(tmp_path / "lin").states, expected_states(ds.timestamps), atol=1e-6)


@pytest.mark.parametrize("flavour", ["ros2", "foxglove", "json"])
@pytest.mark.parametrize("encoding", ["jpeg", "png", "rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16"])
def test_every_image_encoding_round_trips(tmp_path, flavour, encoding):
    cam = Cam("/cam/image", encoding, rate=10, pad=3 if encoding in ("rgb8", "mono16") else 0, flavour=flavour)
    spec = Spec(cams=[cam], duration=0.8, state_json=flavour == "json")
    ingest([write_recording(tmp_path / "a.mcap", spec)], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    ticks = T0 + np.arange(5) * int(0.2 * S)
    read = grey_frame_number if encoding.startswith("mono") else frame_number
    assert [read(im) for im in ds.images("cam")] == expected_frames(spec, cam, ticks)
    if not encoding.startswith("mono"):
        assert ds.images("cam")[..., 2].min() >= 196  # the constant blue channel, in the right place


@pytest.mark.parametrize("flavour,encoding", [
    ("ros2", "16UC1"), ("ros2", "32FC1"), ("ros2", "cdepth16"), ("ros2", "cdepth32"),  # compressedDepth: ROS only
    ("foxglove", "16UC1"), ("foxglove", "32FC1"), ("json", "16UC1"), ("json", "32FC1")])
def test_depth_encodings_become_millimetres(tmp_path, flavour, encoding):
    cams = [Cam("/cam_1/color", "jpeg", rate=10, flavour=flavour),
            Cam("/cam_1/depth", encoding, rate=10, flavour=flavour, phase=0.01)]
    spec = Spec(cams=cams, duration=0.8)
    ingest([write_recording(tmp_path / "a.mcap", spec)], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    ticks = ds.timestamps
    assert (ds.depth("cam_1")[:, 5, 5].astype(int) - DEPTH_BASE_MM).tolist() == expected_frames(spec, cams[1], ticks)


def test_crop_and_size(tmp_path):
    cams = [Cam("/cam_1/color", "rgb8", width=32, height=24), Cam("/cam_1/depth", "16UC1", width=64, height=48)]
    path = write_recording(tmp_path / "a.mcap", Spec(cams=cams, duration=0.6))
    ingest([path], tmp_path / "ds", IngestConfig(crop={"cam_1": (4, 2, 16, 12)}, size=8, fit="squash"))
    ds = Dataset.open(tmp_path / "ds")
    c = ds.camera("cam_1")
    assert (c.height, c.width, c.source_height, c.source_width, tuple(c.crop)) == (8, 8, 24, 32, (4, 2, 16, 12))
    assert ds.images("cam_1").shape == (4, 8, 8, 3) and ds.depth("cam_1").shape == (4, 8, 8)
    assert [frame_number(im) for im in ds.images("cam_1")] == [0, 2, 4, 6]
    assert np.unique(ds.depth("cam_1")[1]).tolist() == [DEPTH_BASE_MM + 2]  # nearest: values never mixed
    with pytest.raises(UsageError, match=r"camera cam_1: crop 30,2,16,12 exceeds the image \(32x24\)"):
        ingest([path], tmp_path / "bad", IngestConfig(crop={"*": (30, 2, 16, 12)}))
    with pytest.raises(UsageError, match="`crop` for unknown camera 'cam_9'; cameras: cam_1"):
        ingest([path], tmp_path / "bad", IngestConfig(crop={"cam_9": (0, 0, 4, 4)}))


def test_size_keeps_the_aspect_ratio_by_default(tmp_path, caplog):
    """`fit` crop (default): a 32x24 frame stored at 8x8 is its centre 24x24 square, resized (the
    same pixels as that crop given by hand); of a given crop, its centre square; a square frame
    gets no crop. `fit` squash resizes the whole frame and says so in one warning."""
    path = write_recording(tmp_path / "a.mcap", Spec(cams=[Cam("/cam_1/color", "rgb8", width=32, height=24)],
                                                      duration=0.6))
    ingest([path], tmp_path / "fit", IngestConfig(size=8))
    ingest([path], tmp_path / "hand", IngestConfig(size=8, crop={"*": (4, 0, 24, 24)}, fit="squash"))
    fit, hand = Dataset.open(tmp_path / "fit"), Dataset.open(tmp_path / "hand")
    assert tuple(fit.camera("cam_1").crop) == (4, 0, 24, 24)
    assert np.array_equal(np.asarray(fit.images("cam_1")), np.asarray(hand.images("cam_1")))
    assert json.loads((tmp_path / "fit" / "manifest.json").read_text())["options"]["fit"] == "crop"
    ingest([path], tmp_path / "of_crop", IngestConfig(size=8, crop={"*": (4, 2, 16, 12)}))
    assert tuple(Dataset.open(tmp_path / "of_crop").camera("cam_1").crop) == (6, 2, 12, 12)
    with caplog.at_level("WARNING"):
        ingest([path], tmp_path / "squash", IngestConfig(size=8, fit="squash"))
    assert Dataset.open(tmp_path / "squash").camera("cam_1").crop is None
    assert [r.getMessage() for r in caplog.records if "squashed" in r.getMessage()] == [
        "camera cam_1: 32x24 frames are squashed to 8x8 (the aspect ratio changes; `fit` crop keeps it)"]
    square = write_recording(tmp_path / "sq.mcap", Spec(cams=[Cam("/cam_1/color", "rgb8", width=24, height=24)],
                                                        duration=0.6))
    ingest([square], tmp_path / "square", IngestConfig(size=8))
    assert Dataset.open(tmp_path / "square").camera("cam_1").crop is None
    with pytest.raises(UsageError, match="`fit` must be one of crop, squash, got 'pad'"):
        ingest([path], tmp_path / "bad", IngestConfig(size=8, fit="pad"))


def test_min_motion_keeps_original_tick_indices(tmp_path):
    # joint speeds 0.1 * (1, 2, 3, 4) rad/s: |motion| per 0.2 s tick = 0.1095, so 0.25 keeps every 3rd
    path = write_recording(tmp_path / "a.mcap", Spec(duration=3.0))
    summary = ingest([path], tmp_path / "ds", IngestConfig(min_motion=0.25))
    ds = Dataset.open(tmp_path / "ds")
    assert ds.tick_index.tolist() == [0, 3, 6, 9, 12, 15]
    assert (ds.timestamps - T0).tolist() == [k * int(0.2 * S) for k in (0, 3, 6, 9, 12, 15)]
    assert summary["counts"]["filtered_min_motion"] == 10 and summary["counts"]["ticks"] == 16


def test_short_episode_skipped_for_k_and_next_index_per_episode(tmp_path):
    long = write_recording(tmp_path / "a_long.mcap", Spec(duration=1.0))
    short = write_recording(tmp_path / "b_short.mcap", Spec(duration=0.4))
    summary = ingest([tmp_path], tmp_path / "ds", IngestConfig(skip=3))  # a folder: one episode per file
    ds = Dataset.open(tmp_path / "ds")
    assert [e.name for e in ds.episodes] == ["a_long"] and ds.num_frames == 6
    assert summary["skipped_episodes"] == [{"source": str(short), "reason": "too short for `skip` 3: 3 frame(s) "
                                                                           "kept, needs at least 4"}]
    assert ds.next_indices().tolist() == [3, 4, 5, 5, 5, 5]
    assert long.exists()


def test_nan_states_dropped_and_counted_or_fatal(tmp_path):
    path = write_recording(tmp_path / "a.mcap", Spec(duration=1.0, nan_at=(20, 21, 40)))
    summary = ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert summary["counts"]["nonfinite_states"] == 3 and np.isfinite(ds.states).all()
    np.testing.assert_allclose(ds.states, expected_states(ds.timestamps), atol=1e-6)  # linear across the hole
    with pytest.raises(InputError, match=r"/joint_states: message 20 has non-finite joint positions"):
        ingest([path], tmp_path / "ds2", IngestConfig(fail_on_nan=True))
    assert not (tmp_path / "ds2").exists()


def test_out_of_order_and_duplicate_timestamps(tmp_path):
    spec = Spec(cams=[Cam(rate=10), Cam("/cam_2/image", "rgb8", rate=10)], duration=1.0)
    ingest([write_recording(tmp_path / "sorted.mcap", spec)], tmp_path / "a", IngestConfig())
    messy = Spec(cams=spec.cams, duration=1.0, shuffle=True, duplicate_states=5)
    s = ingest([write_recording(tmp_path / "messy.mcap", messy, chunked=False)], tmp_path / "b", IngestConfig())
    a, b = Dataset.open(tmp_path / "a"), Dataset.open(tmp_path / "b")
    np.testing.assert_array_equal(a.images("cam_1"), b.images("cam_1"))
    np.testing.assert_array_equal(a.images("cam_2"), b.images("cam_2"))
    np.testing.assert_array_equal(a.states, b.states)
    stats = b.episodes[0].stats
    assert stats["duplicates"] == {"/joint_states": 5} and stats["out_of_order"]["/cam_1/color/image_raw/compressed"] > 0
    assert s["num_frames"] == 6


def test_joints_reordered_by_name_and_must_not_change(tmp_path):
    path = write_recording(tmp_path / "a.mcap", Spec(duration=1.0, shuffled_names=True))
    ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert ds.joint_names == JOINTS
    np.testing.assert_allclose(ds.states, expected_states(ds.timestamps), atol=1e-6)
    other = write_recording(tmp_path / "b.mcap", Spec(duration=1.0, joints=["x", "y", "z", "w"]))
    s = ingest([path, other], tmp_path / "ds2", IngestConfig())  # the other joints: skipped, not fatal
    assert s["num_episodes"] == 1 and Dataset.open(tmp_path / "ds2").joint_names == JOINTS
    assert s["skipped_episodes"] == [{"source": str(other), "reason": (
        "topic /joint_states has 4 joints, the dataset has 4 (not in the dataset: x, y, z, w; missing: "
        "joint_0, joint_1, joint_2, joint_3); all episodes (and the command topic) need the same joints")}]


def test_stale_frames_dropped_and_reported(tmp_path):
    spec = Spec(cams=[Cam(rate=10, drop=tuple(range(8, 16)))], duration=3.0)  # no frames 0.8 .. 1.5 s
    summary = ingest([write_recording(tmp_path / "a.mcap", spec)], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    # default tolerance 3 frame periods (0.3 s): ticks 1.2 and 1.4 see a frame from 0.7 s
    assert summary["dropped_ticks"] == {"stale image:cam_1": 2}
    assert 6 not in ds.tick_index.tolist() and 7 not in ds.tick_index.tolist() and ds.num_frames == 14
    summary = ingest([tmp_path / "a.mcap"], tmp_path / "ds2", IngestConfig(tolerance=1.0))
    assert summary["dropped_ticks"] == {} and summary["num_frames"] == 16


def test_time_source_header_or_log(tmp_path):
    spec = Spec(cams=[Cam(rate=10)], duration=1.0, latency_ns=40_000_000)
    path = write_recording(tmp_path / "a.mcap", spec)
    ingest([path], tmp_path / "h", IngestConfig())
    ingest([path], tmp_path / "l", IngestConfig(time_source="log"))
    h, lg = Dataset.open(tmp_path / "h"), Dataset.open(tmp_path / "l")
    assert (h.timestamps - T0).tolist()[:2] == [0, int(0.2 * S)]
    assert (lg.timestamps - T0).tolist()[:2] == [40_000_000, 40_000_000 + int(0.2 * S)]
    assert set(lg.episodes[0].stats["time_source"].values()) == {"log_time"}
    unstamped = write_recording(tmp_path / "u.mcap", Spec(duration=1.0, stamps=False, latency_ns=40_000_000))
    ingest([unstamped], tmp_path / "u", IngestConfig())
    assert set(Dataset.open(tmp_path / "u").episodes[0].stats["time_source"].values()) == {"log_time"}


def test_existing_output_refused_and_atomic_failure(tmp_path):
    good = write_recording(tmp_path / "a.mcap", Spec(duration=0.6))
    ingest([good], tmp_path / "ds", IngestConfig())
    with pytest.raises(OutputExistsError, match="`overwrite`"):
        ingest([good], tmp_path / "ds", IngestConfig())
    bad = truncate(write_recording(tmp_path / "b.mcap", Spec(duration=2.0)), 0.5)
    with pytest.raises(InputError, match=r"b_truncated\.mcap: truncated or corrupt after \d+ of \d+ bytes"):
        ingest([good, bad], tmp_path / "ds", IngestConfig(), overwrite=True)
    assert Dataset.open(tmp_path / "ds").num_frames == 4  # the old dataset is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap", "b.mcap", "b_truncated.mcap", "ds"]


def test_salvage_keeps_prefix_and_reports_lossy(tmp_path):
    full = write_recording(tmp_path / "a.mcap", Spec(duration=3.0), chunk_size=4096)
    cut = truncate(full, 0.5)
    with pytest.raises(LossyResult, match="1 recording\\(s\\) were truncated") as e:
        ingest([cut], tmp_path / "ds", IngestConfig(salvage=True))
    assert e.value.exit_code == 5
    ds = Dataset.open(tmp_path / "ds")
    assert 0 < ds.num_frames < 16 and e.value.result["num_frames"] == ds.num_frames
    assert e.value.result["truncated"] == [str(cut)]
    assert ds.episodes[0].stats["truncated"].startswith("truncated or corrupt after")
    assert [frame_number(im) for im in ds.images("cam_1")] == [2 * k for k in range(ds.num_frames)]


def test_episodes_of_another_image_size_are_skipped_unless_resized(tmp_path):
    a = write_recording(tmp_path / "a.mcap", Spec(cams=[Cam(width=32, height=24)], duration=0.6))
    b = write_recording(tmp_path / "b.mcap", Spec(cams=[Cam(width=40, height=30)], duration=0.6))
    s = ingest([a, b], tmp_path / "ds", IngestConfig())  # the other size: skipped, not fatal
    assert s["num_episodes"] == 1 and s["skipped_episodes"] == [
        {"source": str(b), "reason": "camera cam_1 is 40x30 here but 32x24 in the first recording; "
                                     "pass `size` S to store every episode at S x S"}]
    s = ingest([a, b], tmp_path / "ds", IngestConfig(size=16), overwrite=True)
    assert s["num_episodes"] == 2 and Dataset.open(tmp_path / "ds").images("cam_1").shape == (8, 16, 16, 3)


def test_rosbag2_folder_split_into_files_is_one_episode(tmp_path):
    spec = Spec(cams=[Cam(rate=10), Cam("/cam_2/image", "bgr8", rate=5)], duration=2.0)
    whole = write_recording(tmp_path / "whole.mcap", spec)
    bag = tmp_path / "bag"
    bag.mkdir()
    write_recording(bag / "bag_0.mcap", spec, window=(0.0, 1.03))  # split mid-stream
    write_recording(bag / "bag_1.mcap", spec, window=(1.03, 99.0), summary=False)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n"
                                       "  relative_file_paths:\n    - bag_0.mcap\n    - bag_1.mcap\n")
    s = ingest([bag], tmp_path / "ds", IngestConfig())
    ingest([whole], tmp_path / "ref", IngestConfig())
    ds, ref = Dataset.open(tmp_path / "ds"), Dataset.open(tmp_path / "ref")
    assert s["num_episodes"] == 1 and ds.episodes[0].name == "bag" and ds.num_frames == ref.num_frames == 11
    for cam in ("cam_1", "cam_2"):
        np.testing.assert_array_equal(ds.images(cam), ref.images(cam))
    np.testing.assert_array_equal(ds.states, ref.states)
    assert [f["path"].rsplit("/", 1)[1] for f in s["sources"][0]["files"]] == ["bag_0.mcap", "bag_1.mcap"]


def test_unknown_topic_lists_what_is_there(tmp_path):
    path = write_recording(tmp_path / "a.mcap", Spec(duration=0.6))
    with pytest.raises(UsageError, match=r"no topic '/nope' in .*a\.mcap; topics: /joint_states .*"
                                         r"/cam_1/color/image_raw/compressed"):
        ingest([path], tmp_path / "ds", IngestConfig(state="/nope"))
    with pytest.raises(UsageError, match="`hz` must be > 0"):
        ingest([path], tmp_path / "ds", IngestConfig(hz=0))


@pytest.mark.parametrize("kind", ["ros1", "sqlite3"])
def test_rosbags_formats_ingest_exactly(tmp_path, kind):
    from tests.io.recordings import write_rosbags

    spec = Spec(cams=[Cam("/cam_1/image_raw/compressed", "jpeg", rate=10), Cam("/cam_2/image", "bgr8", rate=7, pad=2),
                      Cam("/cam_2/depth", "16UC1", rate=10)], duration=1.0)
    path = write_rosbags(tmp_path / ("ep.bag" if kind == "ros1" else "ep_bag"), spec, kind)
    ingest([path], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    ticks = T0 + np.arange(6) * int(0.2 * S)
    assert ds.timestamps.tolist() == ticks.tolist()
    assert [frame_number(im) for im in ds.images("cam_1")] == expected_frames(spec, spec.cams[0], ticks)
    assert [frame_number(im) for im in ds.images("cam_2")] == expected_frames(spec, spec.cams[1], ticks)
    assert (ds.depth("cam_2")[:, 0, 0] - DEPTH_BASE_MM).tolist() == expected_frames(spec, spec.cams[2], ticks)
    np.testing.assert_allclose(ds.states, expected_states(ticks), atol=1e-6)


def test_corrupt_frames_drop_their_rows(tmp_path):
    spec = Spec(cams=[Cam(rate=10, corrupt=(4, 10))], duration=2.0)  # frames used by ticks 2 and 5
    s = ingest([write_recording(tmp_path / "a.mcap", spec)], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    assert s["dropped_ticks"] == {"corrupt image:cam_1": 2}
    assert ds.tick_index.tolist() == [0, 1, 3, 4, 6, 7, 8, 9, 10]
    assert [frame_number(im) for im in ds.images("cam_1")] == [0, 2, 6, 8, 12, 14, 16, 18, 20]


def test_episodes_without_usable_data_are_skipped_or_fail(tmp_path):
    ok = write_recording(tmp_path / "a.mcap", Spec(duration=1.0))
    nan = write_recording(tmp_path / "b.mcap", Spec(duration=1.0, nan_at=tuple(range(200))))
    apart = write_recording(tmp_path / "c.mcap", Spec(cams=[Cam(phase=2.0)], duration=3.0, state_duration=1.0))
    s = ingest([ok, nan, apart], tmp_path / "ds", IngestConfig())
    all_nan = "/joint_states has no usable joint state: 101 of 101 messages have non-finite positions (NaN/inf)"
    assert [k["reason"] for k in s["skipped_episodes"]] == [all_nan, "the streams do not overlap in time"]
    assert s["num_episodes"] == 1
    assert [x["status"] for x in s["sources"]] == ["ingested", f"skipped: {all_nan}",
                                                   "skipped: the streams do not overlap in time"]
    with pytest.raises(InputError, match=r"no episode produced frames \(.*b\.mcap: /joint_states has no usable "
                                         r"joint state: 101 of 101 messages have non-finite positions \(NaN/inf\); "
                                         r".*c\.mcap: the streams do not overlap in time\)"):
        ingest([nan, apart], tmp_path / "ds2", IngestConfig())
