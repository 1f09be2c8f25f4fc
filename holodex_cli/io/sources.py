"""Command-line SRC arguments -> recordings, one per episode.

A source is an MCAP file, a ROS 1 ``.bag``, a ROS 2 ``.db3``, a rosbag2 folder (``metadata.yaml``
plus its storage files: one episode even when split), or a folder of any of those (one episode
each, in name order). A LeRobot v3 dataset folder (``meta/info.json``) gives one source per
episode (``holodex_cli.io.lerobot_source``).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

from holodex_cli.errors import InputError
from holodex_cli.registry import load
from holodex_cli.io.recording import Recording

if TYPE_CHECKING:
    from holodex_cli.io.video_config import VideoConfig

log = logging.getLogger(__name__)

RECORDING_SUFFIXES = (".mcap", ".bag", ".db3")

# The readers, by Source.kind: a lazy kind -> "module:function" map. Each function opens a Source
# as a Recording: ``open_source(source, *, salvage, video, scratch)``.
READERS = {
    "mcap": "holodex_cli.io.mcap_source:open_source",
    "rosbag2-mcap": "holodex_cli.io.mcap_source:open_source",
    "ros1-bag": "holodex_cli.io.rosbags_source:open_source",
    "rosbag2-sqlite3": "holodex_cli.io.rosbags_source:open_source",
    "lerobot": "holodex_cli.io.lerobot_source:open_source",
}

# What a SRC path is, asked in this order: lazy "module:function" detectors, each
# ``detect(path, *, entry) -> list[Source] | None``, the sources at ``path`` if it is that format
# and None if it is not. ``entry``: ``path`` is an entry of a folder of recordings, where only what
# its name or a metadata file shows counts. A detector raises InputError for a path that is its
# format but unusable. A new format is a reader module (``open_source`` and ``detect``) and a line
# in each map.
DETECTORS = (
    "holodex_cli.io.lerobot_source:detect",  # a LeRobot v3 dataset folder: one source per episode
    "holodex_cli.io.sources:detect_rosbag2_folder",  # a folder with metadata.yaml
    "holodex_cli.io.sources:detect_recording_file",  # .mcap, .bag, .db3 (or their magic bytes)
)

UNSUPPORTED = ("unsupported recording type (expected .mcap, .bag, .db3 or a rosbag2 folder "
               "with metadata.yaml)")


@dataclass
class Source:
    path: Path
    kind: str  # "mcap", "rosbag2-mcap", "rosbag2-sqlite3", "ros1-bag", "lerobot"
    files: list[Path] = field(default_factory=list)
    name: str = ""
    compressed: bool = False  # rosbag2 per-file/per-message compression
    episode: int | None = None  # lerobot: the episode of the dataset at ``path``

    def open(self, *, salvage: bool = False, video: "VideoConfig | None" = None,
             scratch: Path | None = None) -> Recording:
        """The recording, by the reader registered for this source's kind (``READERS``), with
        its video streams (CompressedVideo in it, files beside it) read as image topics (see
        holodex_cli.io.video_recording). ``scratch``: a folder inside the command's output where
        a reader may keep caches (LeRobot's parquet cache)."""
        return load(READERS[self.kind])(self, salvage=salvage, video=video, scratch=scratch)


def _natural_key(p: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def _rosbag2_info(folder: Path) -> tuple[str, list[str], bool]:
    """storage_identifier, relative_file_paths and whether compressed, from metadata.yaml.

    A minimal reader for the machine-written file (no YAML library is needed for these keys).
    """
    text = (folder / "metadata.yaml").read_text(errors="replace")
    storage = re.search(r"^\s*storage_identifier:\s*['\"]?([\w-]+)", text, re.M)
    files: list[str] = []
    block = re.search(r"^(\s*)relative_file_paths:\s*\n((?:\1\s*-\s*.+\n?)+)", text, re.M)
    if block:
        files = [re.sub(r"^\s*-\s*", "", line).strip().strip("'\"")
                 for line in block.group(2).splitlines() if line.strip()]
    mode = re.search(r"^\s*compression_mode:\s*['\"]?(\w*)", text, re.M)
    compressed = bool(mode and mode.group(1).lower() not in ("", "none"))
    return (storage.group(1) if storage else ""), files, compressed


def _rosbag2_source(folder: Path) -> Source:
    storage, rel, compressed = _rosbag2_info(folder)
    if rel:
        files = [folder / Path(r).name for r in rel]
        missing = [f.name for f in files if not f.exists()]
        if missing and not compressed:
            raise InputError(f"rosbag2 folder lists missing files: {', '.join(missing)}", path=folder)
    else:
        files = sorted((p for p in folder.iterdir() if p.suffix in (".mcap", ".db3")), key=_natural_key)
    if not storage:
        storage = "mcap" if any(f.suffix == ".mcap" for f in files) else "sqlite3"
    if storage == "mcap":
        if compressed:
            raise InputError("rosbag2 file/message compression of MCAP storage is not supported; "
                             "use MCAP's own chunk compression (ros2 bag record --storage-preset-profile)",
                             path=folder)
        return Source(folder, "rosbag2-mcap", files, folder.name)
    if storage == "sqlite3":
        return Source(folder, "rosbag2-sqlite3", files, folder.name, compressed=compressed)
    raise InputError(f"rosbag2 storage {storage!r} is not supported (mcap or sqlite3)", path=folder)


def _recording_file(path: Path, sniff: bool) -> Source | None:
    suffix = path.suffix.lower()
    if suffix not in RECORDING_SUFFIXES and sniff:
        with open(path, "rb") as f:
            head = f.read(13)
        suffix = ".mcap" if head.startswith(b"\x89MCAP") else ".bag" if head.startswith(b"#ROSBAG") else suffix
    if suffix == ".mcap":
        return Source(path, "mcap", [path], path.stem)
    if suffix == ".bag":
        return Source(path, "ros1-bag", [path], path.stem)
    if suffix == ".db3":
        compressed = False
        if (path.parent / "metadata.yaml").exists():
            compressed = _rosbag2_info(path.parent)[2]
        return Source(path.parent if compressed else path, "rosbag2-sqlite3", [path], path.stem,
                      compressed=compressed)
    return None


def detect_recording_file(path: Path, *, entry: bool = False) -> list[Source] | None:
    """A recording file, by its suffix; a file named on the command line also by its magic bytes."""
    if not path.is_file():
        return None
    source = _recording_file(path, sniff=not entry)
    return None if source is None else [source]


def detect_rosbag2_folder(path: Path, *, entry: bool = False) -> list[Source] | None:
    """A rosbag2 folder: ``metadata.yaml`` and its storage files, one episode even when split."""
    if path.is_dir() and (path / "metadata.yaml").exists():
        return [_rosbag2_source(path)]
    return None


def detect(path: Path, *, entry: bool = False) -> list[Source] | None:
    """The sources at ``path`` by the first detector in ``DETECTORS`` that knows it, else None."""
    for target in DETECTORS:
        found = load(target)(path, entry=entry)
        if found is not None:
            return found
    return None


def resolve_sources(paths: Iterable[str | Path]) -> list[Source]:
    """Expand SRC arguments into sources (folders of recordings become one source per entry)."""
    out: list[Source] = []
    seen: set[tuple[Path, int | None]] = set()
    for p in map(Path, paths):
        if not p.exists():
            raise InputError("no such file or directory", path=p)
        found = detect(p)
        if found is None and p.is_dir():
            found = [s for c in sorted(p.iterdir(), key=_natural_key) for s in detect(c, entry=True) or ()]
            if not found:
                raise InputError("no recordings here (.mcap, .bag, .db3 files or rosbag2 folders)", path=p)
        elif found is None:
            raise InputError(UNSUPPORTED, path=p)
        for s in found:
            key = (s.path.resolve(), s.episode)
            if key in seen:
                log.warning("%s given twice; ingesting it once", s.path)
                continue
            seen.add(key)
            out.append(s)
    names: dict[str, int] = {}
    for s in out:  # unique episode names
        n = names.get(s.name, 0)
        names[s.name] = n + 1
        if n:
            s.name = f"{s.name}_{n + 1}"
    return out
