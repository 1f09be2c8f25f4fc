import pytest
from mcap.writer import Writer

from holodex_cli.errors import InputError
from holodex_cli.io.mcap_source import McapRecording
from holodex_cli.io.recording import UndecodableTopic
from tests.io.recordings import Cam, Spec, truncate, write_recording

SPEC = Spec(cams=[Cam(rate=10), Cam(topic="/cam_2/image_raw", encoding="rgb8", rate=7)], duration=1.0,
            state_rate=50, metadata={"holodex.sim": {"task": "spin", "seed": "3"}})
VARIANTS = {
    "zstd": dict(compression="zstd"),
    "lz4": dict(compression="lz4"),
    "uncompressed": dict(compression="none"),
    "unchunked": dict(chunked=False),
    "no-summary": dict(summary=False),
    "unchunked-no-summary": dict(chunked=False, summary=False),
    "tiny-chunks": dict(chunk_size=512),
}


def _all(rec):
    return [(m.topic, m.log_time, m.ordinal, bytes(m.data)) for m in rec.messages(list(rec.topics()))]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = write_recording(tmp_path_factory.mktemp("ref") / "ref.mcap", SPEC)
    with McapRecording(path) as rec:
        return _all(rec), {t: i.count for t, i in rec.topics().items()}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_layout_reads_the_same_messages(tmp_path, reference, variant):
    path = write_recording(tmp_path / f"{variant}.mcap", SPEC, **VARIANTS[variant])
    with McapRecording(path) as rec:
        assert rec.indexed == (variant in ("zstd", "lz4", "uncompressed", "tiny-chunks"))
        assert {t: i.count for t, i in rec.topics().items()} == reference[1]
        got = _all(rec)
        assert sorted(got) == sorted(reference[0])
        per_topic = {}
        for topic, _, ordinal, _ in got:  # ordinals count each topic's messages in file order
            assert ordinal == per_topic.get(topic, 0)
            per_topic[topic] = ordinal + 1
        assert rec.metadata() == {"holodex.sim": {"task": "spin", "seed": "3"}}
        assert rec.truncation is None


def test_reading_a_subset_of_topics(tmp_path):
    path = write_recording(tmp_path / "a.mcap", SPEC, chunk_size=512)
    with McapRecording(path) as rec:
        msgs = list(rec.messages(["/cam_2/image_raw"]))
        assert {m.topic for m in msgs} == {"/cam_2/image_raw"} and len(msgs) == rec.topics()["/cam_2/image_raw"].count
        first = rec.first_messages(["/joint_states", "/cam_2/image_raw"])
        assert first["/joint_states"].ordinal == 0 and first["/cam_2/image_raw"].ordinal == 0


@pytest.mark.parametrize("layout", [dict(), dict(summary=False), dict(chunked=False, summary=False)])
def test_channels_without_messages_count_zero(tmp_path, layout):
    path = tmp_path / "z.mcap"
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=layout.get("chunked", True))
        w.start()
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        w.register_channel("/empty", "cdr", sid)
        busy = w.register_channel("/busy", "cdr", sid)
        w.add_message(busy, log_time=5, data=b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", publish_time=5)
        w.finish()
    with McapRecording(path) as rec:
        assert {t: i.count for t, i in rec.topics().items()} == {"/empty": 0, "/busy": 1}


@pytest.mark.parametrize("layout", [dict(), dict(chunked=False)])
def test_truncated_file_is_named_with_how_far_it_read(tmp_path, layout):
    path = write_recording(tmp_path / "t.mcap", SPEC, chunk_size=2048, **layout)
    cut = truncate(path, 0.6)
    with pytest.raises(InputError, match=r"t_truncated\.mcap: truncated or corrupt after \d+ of \d+ bytes "
                                         r"\(\d+ messages readable; unexpected end of file\); pass `salvage`"):
        McapRecording(cut)
    with McapRecording(cut, salvage=True) as rec:
        assert rec.truncation is not None and rec.truncation.bytes_read <= cut.stat().st_size
        got = _all(rec)
    with McapRecording(path) as full:
        ref = _all(full)
    assert 0 < len(got) < len(ref)
    assert got == ref[:len(got)]  # exactly the readable prefix, in file order


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world, not mcap")
    with pytest.raises(InputError, match=r"x\.mcap: not an MCAP file \(bad magic bytes\)"):
        McapRecording(p)


def test_undecodable_channels_are_reported_not_fatal(tmp_path):
    path = tmp_path / "u.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        bad = w.register_schema("pkg/srv/Weird_Event", "ros2msg", b"---\nnot a msg\n%%%")
        good = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        w.add_message(w.register_channel("/weird", "cdr", bad), log_time=1, data=b"\0\1\0\0", publish_time=1)
        w.add_message(w.register_channel("/flat", "flatbuffer", 0), log_time=2, data=b"??", publish_time=2)
        w.add_message(w.register_channel("/ok", "cdr", good), log_time=3,
                      data=b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", publish_time=3)
        w.finish()
    with McapRecording(path) as rec:
        bad_topics = rec.undecodable()
        assert set(bad_topics) == {"/weird", "/flat"}
        assert "Weird_Event cannot be parsed" in bad_topics["/weird"]
        assert "no decoder for message encoding 'flatbuffer'" in bad_topics["/flat"]
        with pytest.raises(UndecodableTopic):
            rec.decoder("/weird")
        assert rec.decode(rec.first_messages(["/ok"])["/ok"]).data == "hi"


def test_reads_side_by_side_report_the_slowest_position_and_never_go_back(tmp_path):
    path = write_recording(tmp_path / "two.mcap", SPEC, chunk_size=512)
    with McapRecording(path) as rec:
        fast, slow = rec.messages(list(rec.topics())), rec.messages(["/cam_2/image_raw"])
        next(slow), next(fast)  # both started (each from the start of the file)
        seen = [rec.stats.bytes_read]
        for _ in fast:  # one reader runs to the end while the other waits at its first message
            seen.append(rec.stats.bytes_read)
        assert seen == sorted(seen) and rec.stats.bytes_read < rec.size_bytes  # held by `slow`
        for _ in slow:
            seen.append(rec.stats.bytes_read)
        assert seen == sorted(seen) and rec.stats.bytes_read == rec.size_bytes
        assert rec.stats.messages == (sum(i.count for i in rec.topics().values())
                                      + rec.topics()["/cam_2/image_raw"].count)


def test_read_stats_follow_the_slowest_running_read():
    from holodex_cli.io.recording import ReadStats

    stats = ReadStats()
    a, b = stats.start(), stats.start()
    stats.at(a, 100)
    assert stats.bytes_read == 0  # b has not moved
    stats.at(b, 40)
    assert stats.bytes_read == 40
    stats.end(b, 40)  # b stopped early (closed): a alone counts now
    assert stats.bytes_read == 100
    stats.end(a, 250)
    assert stats.bytes_read == 250
    stats.count(3)
    stats.count()
    assert stats.messages == 4


def test_the_message_count_is_exact_for_a_split_recording_and_a_read_stopped_early(tmp_path):
    """Reads add their messages to the stats once per chunk (a lock), and the rest when they end."""
    from holodex_cli.io.recording import ConcatRecording

    paths = [write_recording(tmp_path / f"part_{i}.mcap", SPEC, chunk_size=512) for i in range(2)]
    parts = [McapRecording(p) for p in paths]
    rec = ConcatRecording(tmp_path, parts, "mcap")
    total = sum(i.count for i in rec.topics().values())
    assert sum(1 for _ in rec.messages(list(rec.topics()))) == total > 20
    assert rec.stats.messages == total and [p.stats.messages for p in parts] == [total // 2] * 2
    it = rec.messages(list(rec.topics()))
    for _ in range(7):
        next(it)
    it.close()  # stopped early: the 7 it read count, nothing more
    assert rec.stats.messages == total + 7
    for p in parts:
        p.close()
