"""Pass 1 of ingest: read the selected streams' timing and the joint states, but no pixels.

Image messages are decoded only far enough to read their stamp (their pixel bytes are dropped
at once), so memory holds a few integers per frame however long the recording is. Joint states
(hundreds a second, the pass's bulk) are decoded in runs of alike messages (``_JointRun``).
"""

from __future__ import annotations

import logging
from array import array
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from holodex_cli.errors import InputError
from holodex_cli.io.align import ClockFaults, SortedStream, choose_time_source, clock_faults, sort_stream
from holodex_cli.io import cdr_fast
from holodex_cli.io.messages import IMAGE_KINDS, JointMessage, normalise_type, stamp_ns, to_joints
from holodex_cli.io.recording import Recording, UndecodableTopic

log = logging.getLogger(__name__)


@dataclass
class Stream:
    """One topic's samples after the time choice, sorted and de-duplicated."""

    topic: str
    time_source: str  # "header.stamp", "log_time", or "log_time (header.stamp implausible: ...)"
    sorted: SortedStream
    ordinals: np.ndarray  # file-order ordinal of each sorted sample
    count: int  # messages read (before dropping)
    values: np.ndarray | None = None  # joints: (n, D) positions of the sorted samples
    names: list[str] | None = None  # joints: order of the value columns
    nonfinite: int = 0  # joints: messages dropped for NaN/inf positions
    malformed: int = 0  # joints: messages dropped for an empty or mis-sized position
    stamp_problem: str | None = None  # what was implausible about the header stamps
    backdated: int = 0  # messages dropped: back-dated bursts (``align.clock_faults``)
    after_reset: int = 0  # messages dropped: from a clock reset on
    clock_fault: str | None = None  # what was out of line in time, when something was dropped

    @property
    def times(self) -> np.ndarray:
        return self.sorted.times


def _unnamed(n: int) -> tuple[str, ...]:
    """The names of the joints of a JointState that carries none: j0, j1, ... in message order."""
    return tuple(f"j{i}" for i in range(n))


class _JointCollector:
    def __init__(self, topic: str, fail_on_nan: bool, path: Any):
        self.topic, self.fail_on_nan, self.path = topic, fail_on_nan, path
        self.names: list[str] | None = None
        self._reorder: dict[tuple[str, ...], np.ndarray | None] = {}
        self.rows = array("d")  # kept positions, flattened (8 bytes a value, however long the recording)
        self.nonfinite = 0
        self.malformed = 0

    def add(self, j: JointMessage, ordinal: int) -> bool:
        names = tuple(j.names) if j.names else _unnamed(j.position.size)
        if self.names is None:
            if j.position.size == 0 or len(names) != j.position.size:
                self.malformed += 1
                return False
            self.names = list(names)
            if not j.names:
                log.warning("%s: %s: the joint states carry no joint names; the dataset names the "
                            "%d joints %s in message order", self.path, self.topic, len(names),
                            ", ".join(names))
            self._reorder[names] = None
        perm = self._reorder.get(names, False)
        if perm is False:
            if sorted(names) != sorted(self.names):
                raise InputError(f"{self.topic}: message {ordinal} has joints {list(names)}, the first "
                                 f"message had {self.names}; the joint set must not change", path=self.path)
            pos = {n: i for i, n in enumerate(names)}
            perm = np.array([pos[n] for n in self.names])
            self._reorder[names] = perm
        if j.position.size != len(self.names):
            self.malformed += 1
            return False
        position = j.position if perm is None else j.position[perm]
        if not np.isfinite(position).all():
            if self.fail_on_nan:
                raise InputError(f"{self.topic}: message {ordinal} has non-finite joint positions "
                                 f"{position.tolist()}; without `fail_on_nan` such messages are dropped",
                                 path=self.path)
            self.nonfinite += 1
            return False
        self.rows.extend(position.tolist())
        return True

    def add_rows(self, names: tuple[str, ...], positions: np.ndarray, ordinals: np.ndarray) -> np.ndarray:
        """``add`` for many messages of one name list that ``add`` already took once: (n,) kept."""
        perm = self._reorder[names or _unnamed(positions.shape[1])]
        if perm is not None:
            positions = positions[:, perm]
        finite = np.isfinite(positions).all(axis=1)
        if not finite.all():
            bad = int(np.argmin(finite))
            if self.fail_on_nan:
                raise InputError(f"{self.topic}: message {int(ordinals[bad])} has non-finite joint "
                                 f"positions {positions[bad].tolist()}; without `fail_on_nan` such "
                                 f"messages are dropped", path=self.path)
            self.nonfinite += int((~finite).sum())
            positions = positions[finite]
        self.rows.frombytes(np.ascontiguousarray(positions, np.float64).tobytes())
        return finite


class _JointRun:
    """JointState messages laid out like the last one decoded in full (``cdr_fast.JointLayout``),
    held as their raw stamp and position bytes and decoded together: per message a slice
    comparison and two copies instead of a parse (the timing pass's main cost)."""

    FLUSH = 8192  # messages held at most

    def __init__(self, layout: cdr_fast.JointLayout):
        self.layout = layout
        self.stamps, self.positions = bytearray(), bytearray()
        self.ordinals, self.logs = array("q"), array("q")
        self._end = layout.offset + 8 * layout.count

    def take(self, data: bytes | memoryview, ordinal: int, log_time: int) -> bool:
        if not self.layout.matches(data):
            return False
        self.stamps += data[4:12]
        self.positions += data[self.layout.offset:self._end]
        self.ordinals.append(ordinal)
        self.logs.append(log_time)
        return True

    def __len__(self) -> int:
        return len(self.ordinals)

    def flush(self, collector: _JointCollector, stamps: array, logs: array, ordinals: array) -> None:
        """Decode the held messages into ``collector`` and the topic's stamp arrays."""
        if not self.ordinals:
            return
        ns, positions = cdr_fast.joint_rows(self.layout, self.stamps, self.positions)
        ords, lts = _np(self.ordinals), _np(self.logs)
        kept = collector.add_rows(self.layout.names, positions, ords)
        stamps.frombytes(ns[kept].tobytes())
        logs.frombytes(lts[kept].tobytes())
        ordinals.frombytes(ords[kept].tobytes())
        self.stamps, self.positions = bytearray(), bytearray()
        self.ordinals, self.logs = array("q"), array("q")


def _is_ros2(rec: Recording, topic: str, type_name: str) -> bool:
    info = rec.topics()[topic]
    return info.encoding == "cdr" and normalise_type(info.type) == type_name


def _stamp_reader(rec: Recording, topic: str) -> Callable[[bytes], int | None]:
    """The cheapest way to an image message's stamp: the CDR header fast path, else decode."""
    dec = rec.decoder(topic)
    if _is_ros2(rec, topic, "sensor_msgs/Image") or _is_ros2(rec, topic, "sensor_msgs/CompressedImage"):
        def fast(data: bytes) -> int | None:
            stamp = cdr_fast.header_stamp(data)
            return stamp if stamp is not None else stamp_ns(dec(bytes(data)))
        return fast
    return lambda data: stamp_ns(dec(bytes(data)))


def _joint_reader(rec: Recording, topic: str) -> Callable[[bytes], JointMessage]:
    dec = rec.decoder(topic)
    if _is_ros2(rec, topic, "sensor_msgs/JointState"):
        def fast(data: bytes) -> JointMessage:
            msg = cdr_fast.joint_state(data)
            return msg if msg is not None else to_joints(dec(bytes(data)))
        return fast
    return lambda data: to_joints(dec(bytes(data)))


def _np(a: array) -> np.ndarray:
    return np.frombuffer(a, np.int64) if len(a) else np.zeros(0, np.int64)


def _describe_source(rec: Recording, topic: str, source: str, problem: str | None) -> str:
    """The stream's time source as the manifest records it; warns about implausible stamps."""
    if problem is None:
        return source
    if source == "log_time":
        log.warning("%s: %s: %s; using log_time for this stream (recorded in the dataset's "
                    "time_source; `time_source` header keeps the stamps)", rec.path, topic, problem)
        return f"log_time (header.stamp implausible: {problem})"
    log.warning("%s: %s: %s; kept header.stamp as `time_source` header asks (frames may be "
                "misaligned)", rec.path, topic, problem)
    return f"header.stamp (implausible, kept by `time_source` header: {problem})"


def scan(rec: Recording, topics: list[str], *, time_source: str = "auto", fail_on_nan: bool = False,
         on_progress: Callable[[int], None] | None = None) -> dict[str, Stream]:
    """Read timing (and joint positions) of ``topics``; one sorted :class:`Stream` per topic."""
    infos = rec.topics()
    stamp_of: dict[str, Callable[[bytes], int | None]] = {}
    joints: dict[str, _JointCollector] = {}
    decoders: dict[str, Callable[[bytes], JointMessage]] = {}
    for t in topics:
        try:
            if infos[t].kind in IMAGE_KINDS:
                stamp_of[t] = _stamp_reader(rec, t)
            else:
                decoders[t] = _joint_reader(rec, t)
                joints[t] = _JointCollector(t, fail_on_nan, rec.path)
        except UndecodableTopic as e:
            raise InputError(f"topic {t} cannot be decoded: {e}", path=rec.path) from None
    stamps = {t: array("q") for t in topics}  # compact: 8 bytes a message
    logs = {t: array("q") for t in topics}
    ordinals = {t: array("q") for t in topics}
    counts = dict.fromkeys(topics, 0)
    batchable = {t for t in joints if _is_ros2(rec, t, "sensor_msgs/JointState")}
    runs: dict[str, _JointRun] = {}

    def flush(t: str) -> None:
        run = runs.pop(t, None)
        if run is not None:
            run.flush(joints[t], stamps[t], logs[t], ordinals[t])

    for i, m in enumerate(rec.messages(topics)):
        counts[m.topic] += 1
        if on_progress is not None and i % 512 == 0:
            on_progress(rec.stats.bytes_read)
        run = runs.get(m.topic)
        if run is not None:
            if run.take(m.data, m.ordinal, m.log_time):
                if len(run) >= _JointRun.FLUSH:
                    run.flush(joints[m.topic], stamps[m.topic], logs[m.topic], ordinals[m.topic])
                continue
            flush(m.topic)  # another layout: what is held goes first, in order
        try:
            if m.topic in stamp_of:
                stamp = stamp_of[m.topic](m.data)
            else:
                # a JointState's layout comes with its first parse: the next ones like it go in a run
                fast = cdr_fast.joint_state_and_layout(m.data) if m.topic in batchable else None
                msg, layout = fast if fast is not None else (decoders[m.topic](m.data), None)
                if not joints[m.topic].add(msg, m.ordinal):
                    continue
                stamp = msg.stamp_ns
        except InputError:
            raise
        except Exception as e:
            raise InputError(f"topic {m.topic}: message {m.ordinal} does not decode "
                             f"({type(e).__name__}: {e})", path=rec.path) from None
        stamps[m.topic].append(stamp or 0)
        logs[m.topic].append(m.log_time)
        ordinals[m.topic].append(m.ordinal)
        if m.topic in joints and layout is not None:
            runs[m.topic] = _JointRun(layout)
    for t in list(runs):
        flush(t)
    if on_progress is not None:
        on_progress(rec.stats.bytes_read)
    choices = {t: choose_time_source(_np(stamps[t]), _np(logs[t]), time_source) for t in topics}
    faults = {t: clock_faults(c.times) for t, c in choices.items()}
    if any(f.disordered for f in faults.values()):  # a file stored out of time order: sort only
        faults = {t: ClockFaults(np.ones(len(c.times), bool)) for t, c in choices.items()}
    out: dict[str, Stream] = {}
    for t in topics:
        choice, fault = choices[t], faults[t]
        source = _describe_source(rec, t, choice.source, choice.problem)
        keep = fault.keep
        s = sort_stream(choice.times[keep])
        stream = Stream(t, source, s, _np(ordinals[t])[keep][s.index], counts[t],
                        stamp_problem=choice.problem, backdated=fault.backdated,
                        after_reset=fault.after_reset, clock_fault=fault.describe(choice.times))
        if stream.clock_fault:
            log.warning("%s: %s (%s): %s", rec.path, t, choice.source, stream.clock_fault)
        if t in joints:
            jc = joints[t]
            d = len(jc.names or [])
            values = np.frombuffer(jc.rows, np.float64).reshape(-1, d) if d else np.zeros((0, 0))
            stream.values, stream.names = values[keep][s.index], jc.names
            stream.nonfinite, stream.malformed = jc.nonfinite, jc.malformed
        out[t] = stream
    return out
