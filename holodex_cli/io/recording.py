"""The reader abstraction every recording format implements.

A :class:`Recording` lists its topics and streams raw messages of chosen topics in file order,
each tagged with its per-topic ordinal (its index among that topic's messages in file order), so
that a second pass can pick out exactly the messages a first pass chose. Decoding is separate
(``decoder(topic)``), so a pass that needs only timestamps or only a few frames never decodes the
rest. Messages are NOT sorted by time: callers sort per topic (see ``holodex_cli.io.align``).
"""

from __future__ import annotations

import abc
import itertools
import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Collection, Iterator

from holodex_cli.errors import InputError
from holodex_cli.io.messages import kind_of

log = logging.getLogger(__name__)


@dataclass
class TopicInfo:
    name: str
    type: str  # schema / message type name as recorded, e.g. "sensor_msgs/msg/Image"
    encoding: str  # message encoding: "cdr", "protobuf", "json", "ros1"
    count: int = 0  # messages on the topic (0 when the channel holds none)

    @property
    def kind(self) -> str | None:
        return kind_of(self.type)


@dataclass
class RawMessage:
    topic: str
    log_time: int  # ns
    ordinal: int  # index among this topic's messages, in file order
    data: bytes | memoryview


@dataclass
class Truncation:
    """How far a damaged/truncated recording could be read."""

    bytes_read: int
    total_bytes: int
    messages_read: int
    error: str

    def describe(self) -> str:
        return (f"truncated or corrupt after {self.bytes_read} of {self.total_bytes} bytes "
                f"({self.messages_read} messages readable; {self.error})")


class UndecodableTopic(Exception):
    """A topic whose schema or messages the available decoders cannot handle."""


class ReadStats:
    """How far reading a recording has got (progress bars), and the messages read.

    Several reads of one recording may run at once (video streams decoded apart, each in its
    own thread): each reports its own position between ``start`` and ``end``, and
    ``bytes_read`` is the position every running read has passed (the slowest one's), so it
    moves forward only, instead of jumping between the readers.
    """

    def __init__(self) -> None:
        self.bytes_read = 0
        self.messages = 0
        self._at: dict[int, int] = {}
        self._lock = threading.Lock()
        self._reads = itertools.count()

    def start(self) -> int:
        """A new read, at the start of the file; its id for ``at`` and ``end``."""
        with self._lock:
            read = next(self._reads)
            self._at[read] = 0
            self.bytes_read = 0
            return read

    def at(self, read: int, position: int) -> None:
        with self._lock:
            self._at[read] = position
            self.bytes_read = min(self._at.values())

    def count(self, n: int = 1) -> None:
        """``n`` more messages read (by any of the reads running at once)."""
        with self._lock:
            self.messages += n

    def end(self, read: int, position: int) -> None:
        """``read`` stopped at ``position`` (the file's size when it read to the end)."""
        with self._lock:
            self._at.pop(read, None)
            self.bytes_read = min(self._at.values()) if self._at else position


class Recording(abc.ABC):
    """One episode's recording: a file or a bag directory (possibly split into several files)."""

    format: str = "?"

    def __init__(self, path: Path, *, salvage: bool = False):
        self.path = Path(path)
        self.salvage = salvage
        self.truncation: Truncation | None = None
        self.stats = ReadStats()
        self._decoders: dict[str, Callable[[bytes], Any]] = {}
        self._undecodable: dict[str, str] = {}

    # -- what is in it -----------------------------------------------------------------------
    @abc.abstractmethod
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic (also those with zero messages), by name."""

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records ``{record_name: {key: value}}`` (MCAP metadata; empty otherwise)."""
        return {}

    @property
    @abc.abstractmethod
    def size_bytes(self) -> int:
        """Total bytes on disk (for progress)."""

    @property
    def files(self) -> list[Path]:
        """The files that make up this recording (for hashing)."""
        return [self.path]

    @property
    def concurrent_reads(self) -> bool:
        """Whether ``messages`` may run in several threads at once (each call reading the files
        on its own); a reader sharing one handle or connection between calls says no."""
        return False

    # -- reading -----------------------------------------------------------------------------
    @abc.abstractmethod
    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        """Raw messages of ``topics`` in file order. On truncation: raise InputError, or with
        ``salvage`` record ``self.truncation`` and stop."""

    @abc.abstractmethod
    def _make_decoder(self, topic: str) -> Callable[[bytes], Any]:
        """A bytes -> message decoder, or raise UndecodableTopic."""

    def decoder(self, topic: str) -> Callable[[bytes], Any]:
        """The decoder for one topic (cached); raises UndecodableTopic with the reason."""
        if topic in self._undecodable:
            raise UndecodableTopic(self._undecodable[topic])
        dec = self._decoders.get(topic)
        if dec is None:
            try:
                dec = self._make_decoder(topic)
            except UndecodableTopic as e:
                self._undecodable[topic] = str(e)
                raise
            except Exception as e:  # schema parsers raise all kinds of things
                reason = f"{type(e).__name__}: {e}".strip().rstrip(":")
                self._undecodable[topic] = reason
                raise UndecodableTopic(reason) from None
            self._decoders[topic] = dec
        return dec

    def decode(self, msg: RawMessage) -> Any:
        data = msg.data if isinstance(msg.data, bytes) else bytes(msg.data)
        try:
            return self.decoder(msg.topic)(data)
        except UndecodableTopic:
            raise
        except Exception as e:
            raise UndecodableTopic(f"message {msg.ordinal} does not decode: {type(e).__name__}: {e}") from None

    def first_messages(self, topics: Collection[str]) -> dict[str, RawMessage]:
        """The first message (in file order) of each of ``topics`` that has one."""
        wanted = {t for t in topics if self.topics().get(t, TopicInfo(t, "", "")).count != 0}
        found: dict[str, RawMessage] = {}
        if not wanted:
            return found
        it = self.messages(wanted)
        try:
            for m in it:
                if m.topic not in found:
                    found[m.topic] = m
                    if len(found) == len(wanted):
                        break
        finally:
            close = getattr(it, "close", None)
            if close:
                close()
        return found

    def undecodable(self, probe: bool = True) -> dict[str, str]:
        """Topics that cannot be decoded and why; ``probe`` decodes each topic's first message."""
        topics = self.topics()
        for name in topics:
            try:
                self.decoder(name)
            except UndecodableTopic:
                pass
        if probe:
            firsts = self.first_messages([t for t in topics if t not in self._undecodable])
            for m in firsts.values():
                try:
                    self.decode(m)
                except UndecodableTopic as e:
                    self._undecodable[m.topic] = str(e)
        return dict(self._undecodable)

    def _truncated(self, trunc: Truncation) -> None:
        """Handle a read that ended early: remember it, and fail unless salvaging."""
        first = self.truncation is None
        self.truncation = trunc
        if not self.salvage:
            raise InputError(f"{trunc.describe()}; pass `salvage` to keep the readable prefix",
                             path=self.path)
        if first:
            log.warning("%s: %s; keeping the readable prefix (`salvage`)", self.path, trunc.describe())

    def close(self) -> None:
        pass

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class ConcatRecording(Recording):
    """Several files of one split bag read as one recording (ordinals continue across parts)."""

    def __init__(self, path: Path, parts: list[Recording], fmt: str, *, salvage: bool = False):
        super().__init__(path, salvage=salvage)
        self.parts = parts
        self.format = fmt
        self._topics: dict[str, TopicInfo] | None = None

    def topics(self) -> dict[str, TopicInfo]:
        if self._topics is None:
            merged: dict[str, TopicInfo] = {}
            for p in self.parts:
                for name, t in p.topics().items():
                    if name in merged:
                        merged[name].count += t.count
                    else:
                        merged[name] = TopicInfo(t.name, t.type, t.encoding, t.count)
            self._topics = merged
        return self._topics

    def metadata(self) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {}
        for p in self.parts:
            for name, md in p.metadata().items():
                out.setdefault(name, {}).update(md)
        return out

    @property
    def size_bytes(self) -> int:
        return sum(p.size_bytes for p in self.parts)

    @property
    def files(self) -> list[Path]:
        return [f for p in self.parts for f in p.files]

    @property
    def concurrent_reads(self) -> bool:
        return all(p.concurrent_reads for p in self.parts)

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        offsets: dict[str, int] = {}
        base_bytes = position = 0
        done = counted = 0  # messages read; of them, added to the stats (when the position moves)
        read = self.stats.start()
        try:
            for p in self.parts:
                p.salvage = self.salvage
                counts: dict[str, int] = {}
                part_topics = [t for t in topics if t in p.topics()]
                for m in p.messages(part_topics):
                    counts[m.topic] = m.ordinal + 1
                    done += 1
                    if base_bytes + p.stats.bytes_read != position:  # (it moves per chunk)
                        position = base_bytes + p.stats.bytes_read
                        self.stats.count(done - counted)
                        counted = done
                        self.stats.at(read, position)
                    yield RawMessage(m.topic, m.log_time, m.ordinal + offsets.get(m.topic, 0), m.data)
                for t, n in counts.items():
                    offsets[t] = offsets.get(t, 0) + n
                if p.truncation is not None:  # a damaged part ends the readable prefix
                    self.truncation = p.truncation
                    position = base_bytes + p.stats.bytes_read
                    return
                base_bytes = position = base_bytes + p.size_bytes
                self.stats.at(read, position)
        finally:
            self.stats.count(done - counted)
            self.stats.end(read, position)

    def _make_decoder(self, topic: str) -> Callable[[bytes], Any]:
        for p in self.parts:
            if topic in p.topics():
                return p.decoder(topic)
        raise UndecodableTopic(f"no topic {topic}")

    def close(self) -> None:
        for p in self.parts:
            p.close()
