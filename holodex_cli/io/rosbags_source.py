"""ROS 1 ``.bag`` files and ROS 2 sqlite3 (``.db3``) bags, read through the optional ``rosbags``
library (``pip install 'holodex-vinn[rosbags]'``).

ROS 1 bags carry their message definitions; ROS 2 sqlite3 bags are decoded with rosbags' bundled
ROS 2 type store (plus any full definitions stored in the bag for types it does not know).
Each ``.db3`` file is opened on its own: rosbags' directory reader matches the topics of
``metadata.yaml`` against those in the database by QoS too, and yields nothing when they differ
(as in bags written by some rosbag2 versions).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Collection, Iterator

from holodex_cli.errors import InputError
from holodex_cli.extras import install_hint
from holodex_cli.io.recording import RawMessage, Recording, TopicInfo, UndecodableTopic

if TYPE_CHECKING:
    from holodex_cli.io.sources import Source
    from holodex_cli.io.video_config import VideoConfig

log = logging.getLogger(__name__)


def require_rosbags(path: Path, what: str) -> None:
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise InputError(f"reading {what} needs the optional 'rosbags' package; install it with "
                         f"{install_hint('rosbags')}", path=path) from None


class _RosbagsRecording(Recording):
    """Shared parts: topics from connections, messages in bag order with per-topic ordinals."""

    encoding = "cdr"

    def __init__(self, path: Path, *, salvage: bool = False):
        super().__init__(path, salvage=salvage)
        self._readers: list[Any] = []
        self._connections: list[Any] = []

    def _open_all(self, opener: Callable[[], list[Any]]) -> None:
        try:
            self._readers = opener()
            for r in self._readers:
                r.open()
        except InputError:
            raise
        except Exception as e:
            self.close()
            raise InputError(f"not a readable recording: cannot read it as {self.format} "
                             f"({type(e).__name__}: {e}); the file may be truncated or corrupt",
                             path=self.path) from None
        self._connections = [c for r in self._readers for c in r.connections]

    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for c in self._connections:
            if c.topic in out:
                out[c.topic].count += int(c.msgcount or 0)
            else:
                out[c.topic] = TopicInfo(c.topic, c.msgtype, self.encoding, int(c.msgcount or 0))
        return out

    @property
    def size_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.files)

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        wanted = set(topics)
        total = sum(int(c.msgcount or 0) for c in self._connections if c.topic in wanted) or 1
        size = self.size_bytes
        ordinals: dict[str, int] = {}
        self.stats.messages = 0
        for reader in self._readers:
            conns = [c for c in reader.connections if c.topic in wanted]
            if not conns:
                continue
            try:
                for conn, timestamp, raw in reader.messages(connections=conns):
                    n = ordinals.get(conn.topic, 0)
                    ordinals[conn.topic] = n + 1
                    self.stats.messages += 1
                    self.stats.bytes_read = min(size, size * self.stats.messages // total)
                    yield RawMessage(conn.topic, int(timestamp), n, raw)
            except (GeneratorExit, KeyboardInterrupt):
                raise
            except Exception as e:
                raise InputError(f"{self.format} unreadable after {self.stats.messages} messages "
                                 f"({type(e).__name__}: {e})", path=self.path) from None
        self.stats.bytes_read = size

    def _msgtype(self, topic: str) -> str:
        conn = next((c for c in self._connections if c.topic == topic), None)
        if conn is None:
            raise UndecodableTopic(f"no topic {topic}")
        return conn.msgtype

    def close(self) -> None:
        for r in self._readers:
            try:
                r.close()
            except Exception:
                pass


class Ros1BagRecording(_RosbagsRecording):
    format = "ros1-bag"
    encoding = "ros1"

    def __init__(self, path: str | Path, *, salvage: bool = False):
        super().__init__(Path(path), salvage=salvage)
        require_rosbags(self.path, "ROS 1 bags")
        from rosbags.highlevel import AnyReader

        self._open_all(lambda: [AnyReader([self.path])])

    def _make_decoder(self, topic: str) -> Callable[[bytes], Any]:
        msgtype = self._msgtype(topic)
        reader = self._readers[0]
        if msgtype not in reader.typestore.fielddefs:
            raise UndecodableTopic(f"no message definition for {msgtype}")
        return lambda data: reader.deserialize(data, msgtype)


class Rosbag2SqliteRecording(_RosbagsRecording):
    """A ROS 2 bag stored as sqlite3: a ``.db3`` file or a folder of them with metadata.yaml."""

    format = "rosbag2-sqlite3"

    def __init__(self, path: str | Path, db_files: list[Path], *, compressed: bool = False,
                 salvage: bool = False):
        super().__init__(Path(path), salvage=salvage)
        require_rosbags(self.path, "ROS 2 sqlite3 (.db3) bags")
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_typestore

        self._db_files = list(db_files)
        if compressed:  # per-file/per-message zstd: only rosbags' directory reader handles it
            self._open_all(lambda: [Reader(self.path)])
        else:
            self._open_all(lambda: [Reader(f) for f in self._db_files])
        self._typestore = get_typestore(Stores.LATEST)
        self._extra_types_tried: set[str] = set()

    @property
    def files(self) -> list[Path]:
        return self._db_files

    def _make_decoder(self, topic: str) -> Callable[[bytes], Any]:
        msgtype = self._msgtype(topic)
        if msgtype not in self._typestore.fielddefs:
            self._register_from_bag(msgtype)
        if msgtype not in self._typestore.fielddefs:
            raise UndecodableTopic(f"no message definition for {msgtype}")
        store = self._typestore
        return lambda data: store.deserialize_cdr(data, msgtype)

    def _register_from_bag(self, msgtype: str) -> None:
        """Register a type the bundled store lacks from a definition stored in the bag."""
        from rosbags.typesys import get_types_from_msg

        if msgtype in self._extra_types_tried:
            return
        self._extra_types_tried.add(msgtype)
        for c in self._connections:
            if c.msgtype == msgtype and getattr(c.msgdef, "data", ""):
                try:
                    self._typestore.register(get_types_from_msg(c.msgdef.data, msgtype))
                    return
                except Exception as e:  # partial or IDL definitions
                    log.debug("cannot register %s from the bag: %s", msgtype, e)


def open_source(source: "Source", *, salvage: bool = False, video: "VideoConfig | None" = None,
                scratch: Path | None = None) -> Recording:
    """The reader registry's opener (``io.sources.READERS``): a ROS 1 bag or a rosbag2 SQLite
    recording; video streams read as image topics."""
    from holodex_cli.io.video_recording import with_video

    if source.kind == "ros1-bag":
        rec: Recording = Ros1BagRecording(source.path, salvage=salvage)
    else:
        rec = Rosbag2SqliteRecording(source.path, source.files, compressed=source.compressed,
                                     salvage=salvage)
    return with_video(rec, video)
