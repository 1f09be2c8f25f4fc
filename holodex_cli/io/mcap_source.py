"""MCAP recordings: ROS 2 CDR, Foxglove protobuf and JSON; chunked or not, any compression,
with or without summary and indexes, and truncated files.

The summary is probed first. With chunk indexes, chunks are read one at a time in file order
(skipping those whose message indexes show none of the wanted topics). Without them
(unchunked files, rosbag2's fastwrite preset) or when the summary cannot be read (a truncated
file) the file is streamed record by record up to the end of its data section, which reads the
readable prefix of a damaged file. Either way messages come in file order, never more than one
chunk in memory: the mcap library's own readers would hold the whole file (see the readers'
docstrings), and callers sort per topic themselves."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Collection, Iterator

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import SeekingReader
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from holodex_cli.errors import InputError
from holodex_cli.io.recording import RawMessage, Recording, TopicInfo, Truncation, UndecodableTopic

if TYPE_CHECKING:
    from holodex_cli.io.sources import Source
    from holodex_cli.io.video_config import VideoConfig

log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"


class JsonDecoderFactory(McapDecoderFactory):
    """Channels with ``json`` message encoding (Foxglove's jsonschema schemas) -> dicts."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return lambda data: json.loads(bytes(data))


def _decoder_factories() -> list[McapDecoderFactory]:
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
    from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

    return [Ros2DecoderFactory(), ProtobufDecoderFactory(), JsonDecoderFactory()]


class McapRecording(Recording):
    format = "mcap"

    def __init__(self, path: str | os.PathLike, *, salvage: bool = False):
        super().__init__(Path(path), salvage=salvage)
        try:
            self._size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                magic = f.read(len(MCAP_MAGIC))
        except OSError as e:
            raise InputError(f"cannot read: {e.strerror}", path=self.path) from None
        if magic != MCAP_MAGIC:
            raise InputError("not an MCAP file (bad magic bytes): not a readable recording", path=self.path)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._metadata: dict[str, dict[str, str]] = {}
        self._indexed = False
        self._chunk_indexes: list[Any] = []
        self.summary_error: str | None = None
        self._scanned = False
        self._probe_summary()
        self._factories = _decoder_factories()

    # -- summary -----------------------------------------------------------------------------
    def _probe_summary(self) -> None:
        with open(self.path, "rb") as f:
            try:
                reader = SeekingReader(f)
                summary = reader.get_summary()
                if summary is not None:
                    metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            except Exception as e:  # a truncated file has no valid footer: stream it instead
                self.summary_error = f"{type(e).__name__}: {e}"
                summary = None
        if summary is None or summary.statistics is None:
            self._scan()
            return
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        # channels that hold no message have no entry in the counts
        self._counts = {cid: summary.statistics.channel_message_counts.get(cid, 0) for cid in self._channels}
        self._metadata = metadata
        self._chunk_indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        self._indexed = len(self._chunk_indexes) > 0

    def _scan(self) -> None:
        """No usable summary: read the file once for schemas, channels, counts and metadata."""
        counts: dict[int, int] = {}
        with open(self.path, "rb") as f:
            messages = 0
            try:
                for record in StreamReader(f).records:
                    if isinstance(record, DataEnd):
                        break  # what follows is the (here unusable) summary
                    if isinstance(record, Message):
                        counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                        messages += 1
                    elif isinstance(record, Schema):
                        self._schemas[record.id] = record
                    elif isinstance(record, Channel):
                        self._channels[record.id] = record
                    elif isinstance(record, Metadata):
                        self._metadata[record.name] = dict(record.metadata)
            except Exception as e:
                if not messages and not self._channels and not self._schemas:
                    raise InputError(f"not a readable recording: nothing past the MCAP magic bytes "
                                     f"can be read ({_describe(e)} at byte {f.tell()} of {self._size}); "
                                     f"the file is corrupt, or cut short before its first message",
                                     path=self.path) from None
                self._counts = {cid: counts.get(cid, 0) for cid in self._channels}
                self._scanned = True
                self._truncated(Truncation(f.tell(), self._size, messages, _describe(e)))
        self._counts = {cid: counts.get(cid, 0) for cid in self._channels}
        self._scanned = True

    @property
    def indexed(self) -> bool:
        return self._indexed

    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for cid, ch in sorted(self._channels.items()):
            schema = self._schemas.get(ch.schema_id)
            if ch.topic in out:
                out[ch.topic].count += self._counts.get(cid, 0)
                continue
            out[ch.topic] = TopicInfo(ch.topic, schema.name if schema else "", ch.message_encoding,
                                      self._counts.get(cid, 0))
        return out

    def metadata(self) -> dict[str, dict[str, str]]:
        return dict(self._metadata)

    @property
    def size_bytes(self) -> int:
        return self._size

    # -- reading -----------------------------------------------------------------------------
    @property
    def concurrent_reads(self) -> bool:
        return True  # each ``messages`` call opens the file itself

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        wanted = set(topics)
        if not wanted:
            return
        ordinals: dict[str, int] = {}
        read = counted = 0  # messages read; of them, added to the stats (once per chunk: a lock)
        reader = self.stats.start()  # this read's position (others may run beside it)
        position = 0

        def at(offset: int) -> None:
            nonlocal position, counted
            position = offset
            self.stats.count(read - counted)
            counted = read
            self.stats.at(reader, offset)

        try:
            with open(self.path, "rb", buffering=1 << 20) as f:
                it = self._iter_chunks(f, wanted, at) if self._indexed else self._iter_stream(f, wanted)
                try:
                    for _, channel, message in it:
                        topic = channel.topic
                        n = ordinals.get(topic, 0)
                        ordinals[topic] = n + 1
                        read += 1
                        if not self._indexed and read % 64 == 0:
                            at(f.tell())  # (a syscall: not per message)
                        yield RawMessage(topic, message.log_time, n, message.data)
                except (GeneratorExit, KeyboardInterrupt):
                    raise
                except Exception as e:
                    self._truncated(Truncation(f.tell(), self._size, read, _describe(e)))
                else:
                    position = self._size
        finally:
            self.stats.count(read - counted)
            self.stats.end(reader, position)

    def _iter_stream(self, f: Any, topics: set[str]) -> Iterator[tuple[None, Channel, Any]]:
        """Messages of ``topics`` read sequentially (no chunk index), one chunk at a time, up to
        the end of the data section. (``NonSeekingReader`` with ``log_time_order=True``, the
        default, would pull the whole file into memory to sort it.)"""
        wanted = {cid: ch for cid, ch in self._channels.items() if ch.topic in topics}
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                for channel_id, log_time, data in _chunk_messages(record):
                    channel = wanted.get(channel_id)
                    if channel is not None:
                        yield None, channel, _Msg(log_time, data)
            elif isinstance(record, Message):
                channel = wanted.get(record.channel_id)
                if channel is not None:
                    yield None, channel, record
            elif isinstance(record, DataEnd):
                return

    def _iter_chunks(self, f: Any, topics: set[str], at: Callable[[int], None]
                     ) -> Iterator[tuple[None, Channel, Any]]:
        """Messages of ``topics`` chunk by chunk in file order, one chunk in memory at a time.

        (``SeekingReader.iter_messages(log_time_order=False)`` queues every chunk before it yields
        the first message, i.e. holds the whole file.) ``at`` is told each chunk's end offset.
        """
        wanted = {cid: ch for cid, ch in self._channels.items() if ch.topic in topics}
        for index in self._chunk_indexes:
            offsets = index.message_index_offsets
            if offsets and not any(cid in offsets for cid in wanted):
                continue  # the message indexes say this chunk has none of these topics
            f.seek(index.chunk_start_offset + 1 + 8)  # opcode and record length
            chunk = Chunk.read(ReadDataStream(f))
            at(index.chunk_start_offset + index.chunk_length)
            for channel_id, log_time, data in _chunk_messages(chunk):
                channel = wanted.get(channel_id)
                if channel is not None:
                    yield None, channel, _Msg(log_time, data)

    def _make_decoder(self, topic: str) -> Callable[[bytes], Any]:
        channel = next((c for c in self._channels.values() if c.topic == topic), None)
        if channel is None:
            raise UndecodableTopic(f"no topic {topic}")
        schema = self._schemas.get(channel.schema_id) if channel.schema_id else None
        for factory in self._factories:
            try:
                with contextlib.redirect_stderr(io.StringIO()):  # the ROS 2 schema parser prints
                    dec = factory.decoder_for(channel.message_encoding, schema)
            except Exception as e:
                detail = str(e).strip()
                raise UndecodableTopic(
                    f"schema {schema.name if schema else '?'!s} cannot be parsed "
                    f"({type(e).__name__}{': ' + detail if detail else ''})") from None
            if dec is not None:
                return dec
        raise UndecodableTopic(
            f"no decoder for message encoding {channel.message_encoding!r}"
            + (f" with {schema.encoding!r} schema {schema.name!r}" if schema else " without a schema"))


class _Msg:
    """The two fields of a message record that readers use."""

    __slots__ = ("log_time", "data")

    def __init__(self, log_time: int, data: memoryview):
        self.log_time = log_time
        self.data = data


_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _chunk_messages(chunk: Chunk) -> Iterator[tuple[int, int, memoryview]]:
    """(channel id, log time, data) of every message record in a chunk, without copying data.

    A tight loop over the decompressed bytes; mcap's ``breakup_chunk`` builds a Python record
    object (and a copy of the payload) for every record, which dominates reading time.
    """
    if chunk.compression == "zstd":
        import zstandard

        raw = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        raw = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        raw = chunk.data
    else:
        raise McapError(f"unsupported chunk compression {chunk.compression!r}")
    view = memoryview(raw)
    pos, end = 0, len(raw)
    head, msg_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
    while pos + 9 <= end:
        opcode, length = head(raw, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise McapError("chunk record runs past the end of its chunk")
        if opcode == 0x05:  # Message
            channel_id, _, log_time, _ = msg_head(raw, body)
            yield channel_id, log_time, view[body + 22:pos]


def _describe(e: BaseException) -> str:
    text = str(e).strip()
    name = type(e).__name__
    if name == "EndOfFile" or not text:
        return "unexpected end of file" if name == "EndOfFile" else name
    return f"{name}: {text}"


def open_source(source: "Source", *, salvage: bool = False, video: "VideoConfig | None" = None,
                scratch: Path | None = None) -> Recording:
    """The reader registry's opener (``io.sources.READERS``): an MCAP file, or a rosbag2 folder's
    MCAP files as one recording; video streams read as image topics."""
    from holodex_cli.io.recording import ConcatRecording
    from holodex_cli.io.video_recording import with_video

    if source.kind == "rosbag2-mcap":
        parts: list[Recording] = [McapRecording(f, salvage=salvage) for f in source.files]
        rec = parts[0] if len(parts) == 1 else ConcatRecording(source.path, parts, "rosbag2-mcap",
                                                                salvage=salvage)
    else:
        rec = McapRecording(source.path, salvage=salvage)
    return with_video(rec, video)
