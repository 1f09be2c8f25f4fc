"""SRC paths -> sources: what each detector claims, folders of recordings, and the registry."""

import logging

import pytest

from holodex_cli.errors import InputError
from holodex_cli.io import sources
from holodex_cli.io.sources import Source, resolve_sources

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _rosbag2(folder, storage="mcap", files=("a_0.mcap",)):
    folder.mkdir()
    listed = "".join(f"    - {f}\n" for f in files)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 8\n"
                                          f"  storage_identifier: {storage}\n"
                                          f"  relative_file_paths:\n{listed}")
    for f in files:
        (folder / f).write_bytes(MCAP_MAGIC)
    return folder


def _kinds(found):
    return [(s.kind, s.name) for s in found]


def test_a_folder_gives_one_source_per_recording_in_natural_order(tmp_path):
    rec = tmp_path / "recs"
    rec.mkdir()
    for name in ("ep10.mcap", "ep2.MCAP", "ep1.bag", "ep3.db3"):
        (rec / name).write_bytes(b"")
    (rec / "notes.txt").write_text("not a recording")
    _rosbag2(rec / "ep4")
    (rec / "lerobot_ds" / "meta").mkdir(parents=True)  # a dataset inside a folder is not an entry
    assert _kinds(resolve_sources([rec])) == [("ros1-bag", "ep1"), ("mcap", "ep2"),
                                              ("rosbag2-sqlite3", "ep3"), ("rosbag2-mcap", "ep4"),
                                              ("mcap", "ep10")]


def test_magic_bytes_count_for_a_file_named_on_the_command_line_only(tmp_path):
    named = tmp_path / "capture"
    named.write_bytes(MCAP_MAGIC)
    assert _kinds(resolve_sources([named])) == [("mcap", "capture")]
    folder = tmp_path / "only_unsuffixed"
    folder.mkdir()
    (folder / "capture").write_bytes(MCAP_MAGIC)
    with pytest.raises(InputError, match="no recordings here") as err:
        resolve_sources([folder])
    assert str(folder) in str(err.value)


def test_a_rosbag2_folder_is_one_episode_even_when_split(tmp_path):
    bag = _rosbag2(tmp_path / "run", files=("run_0.mcap", "run_1.mcap"))
    (found,) = resolve_sources([bag])
    assert (found.kind, found.path, [f.name for f in found.files]) == ("rosbag2-mcap", bag,
                                                                        ["run_0.mcap", "run_1.mcap"])


@pytest.mark.parametrize("make, message", [
    (lambda p: p.write_text("hello"), "unsupported recording type"),
    (lambda p: None, "no such file or directory"),
    (lambda p: _rosbag2(p, storage="bogus"), "rosbag2 storage 'bogus' is not supported"),
    (lambda p: _rosbag2(p, files=("gone.mcap",)) and (p / "gone.mcap").unlink(),
     "rosbag2 folder lists missing files: gone.mcap"),
])
def test_bad_sources_name_the_path(tmp_path, make, message):
    path = tmp_path / "thing"
    make(path)
    with pytest.raises(InputError, match=message) as err:
        resolve_sources([path])
    assert str(path) in str(err.value)


def test_a_source_given_twice_is_ingested_once_and_names_stay_unique(tmp_path, caplog):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first, second = tmp_path / "a" / "ep.mcap", tmp_path / "b" / "ep.mcap"
    first.write_bytes(b"")
    second.write_bytes(b"")
    with caplog.at_level(logging.WARNING):
        found = resolve_sources([first, first, second])
    assert [s.name for s in found] == ["ep", "ep_2"]
    assert "given twice" in caplog.text


def detect_xyz(path, *, entry=False):
    return [Source(path, "xyz", [path], path.stem)] if path.suffix == ".xyz" else None


def test_a_new_format_is_a_detector_line(tmp_path, monkeypatch):
    monkeypatch.setattr(sources, "DETECTORS", ("tests.io.test_sources:detect_xyz", *sources.DETECTORS))
    (tmp_path / "one.xyz").write_bytes(b"")
    (tmp_path / "two.mcap").write_bytes(b"")
    assert _kinds(resolve_sources([tmp_path])) == [("xyz", "one"), ("mcap", "two")]
