"""Real recordings written by real ROS tools (../shared/fixtures/third_party; skipped when absent)."""

import sys

import pytest

from holodex_cli.errors import InputError
from holodex_cli.io.ingest import IngestConfig, ingest
from holodex_cli.io.inspect import inspect_path
from holodex_cli.io.sources import resolve_sources


def source_for(path):
    (source,) = resolve_sources([path])
    return source


def _topics(report):
    return {t["topic"]: t for t in report["topics"]}


def test_talker_has_no_images(third_party, tmp_path):
    path = third_party / "rosbag2" / "talker.mcap"
    with pytest.raises(InputError, match=r"talker\.mcap: no camera images .* topics: /rosout \(rcl_interfaces/msg/Log, "
                                         r"10 msgs\), /parameter_events \(rcl_interfaces/msg/ParameterEvent, 0 msgs\)"):
        ingest([path], tmp_path / "ds", IngestConfig())
    assert not (tmp_path / "ds").exists()
    topics = _topics(inspect_path(path))
    assert topics["/parameter_events"]["count"] == 0  # a channel with no messages: no summary entry
    assert topics["/topic"]["count"] == 10 and topics["/topic"]["rate_hz"] > 0


def test_service_event_channels_are_skipped_and_reported(third_party, tmp_path):
    path = third_party / "rosbag2" / "topics_and_services.mcap"
    report = inspect_path(path)
    assert set(report["undecodable"]) == {"/add_two_ints/_service_event", "/add_two_ints2/_service_event"}
    assert "AddTwoInts_Event cannot be parsed" in report["undecodable"]["/add_two_ints/_service_event"]
    topics = _topics(report)
    assert topics["/add_two_ints/_service_event"]["count"] == 6 and "undecodable" in topics["/add_two_ints/_service_event"]
    assert topics["/parameter_events"]["count"] == 7 and "undecodable" not in topics["/parameter_events"]
    with source_for(path).open() as rec:  # the rest still decodes
        first = rec.first_messages(["/parameter_events"])["/parameter_events"]
        assert rec.decode(first).node
    with pytest.raises(InputError, match="no camera images"):
        ingest([path], tmp_path / "ds", IngestConfig())


def test_uncompressed_chunk_from_older_libmcap(third_party):
    report = inspect_path(third_party / "rosbag2" / "cdr_test_0.mcap")
    assert {t: r["count"] for t, r in _topics(report).items()} == {"/test_topic": 3, "/array_topic": 4}
    assert report["undecodable"] == {} and report["message_count"] == 7
    with source_for(third_party / "rosbag2" / "cdr_test_0.mcap").open() as rec:
        decoded = [rec.decode(m) for m in rec.messages(["/test_topic"])]
        assert len(decoded) == 3 and hasattr(decoded[0], "bool_value")


@pytest.mark.parametrize("name", ["example.bag", "example-bz2.bag"])
def test_ros1_bags_through_rosbags(third_party, tmp_path, name):
    path = third_party / "ros1" / name
    report = inspect_path(path)
    topics = _topics(report)
    assert report["format"] == "ros1-bag" and report["message_count"] == 8647
    assert topics["/turtle1/color_sensor"]["count"] == 1351 and topics["/tf"]["count"] == 2688
    assert abs(topics["/turtle1/pose"]["rate_hz"] - 62.5) < 1
    with source_for(path).open() as rec:
        pose = rec.decode(rec.first_messages(["/turtle1/pose"])["/turtle1/pose"])
        assert hasattr(pose, "theta")
    with pytest.raises(InputError, match="no camera images"):
        ingest([path], tmp_path / "ds", IngestConfig())


def test_ros2_sqlite_bag_through_rosbags(third_party):
    for path in (third_party / "rosbag2" / "talker_db3", third_party / "rosbag2" / "talker_db3" / "talker.db3"):
        report = inspect_path(path)
        topics = _topics(report)
        assert report["format"] == "rosbag2-sqlite3" and report["message_count"] == 20
        assert topics["/topic"]["count"] == 10 and topics["/parameter_events"]["count"] == 0
        with source_for(path).open() as rec:
            assert rec.decode(rec.first_messages(["/topic"])["/topic"]).data == "Hello, world! 0"


def test_missing_rosbags_gives_install_hint(third_party, monkeypatch):
    monkeypatch.setitem(sys.modules, "rosbags", None)
    with pytest.raises(InputError, match=r"example\.bag: reading ROS 1 bags needs the optional 'rosbags' package; "
                                         r'install it with pip install "holodex-vinn\[rosbags\]"'):
        source_for(third_party / "ros1" / "example.bag").open()
