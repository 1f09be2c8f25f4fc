"""Pass 2 of ingest: decode only the chosen image messages and hand out complete rows in order.

Frames arrive in file order, rows must leave in timeline order with every camera (and depth)
present. :class:`RowAssembler` holds the processed (cropped, resized) frames of incomplete rows
and spills them to a scratch file beyond a memory limit, so memory stays bounded even when a
recording stores its topics far apart. Pixel decoding runs on a few threads (OpenCV and torch
release the GIL).
"""

from __future__ import annotations

import collections
import logging
import os
import tempfile
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from holodex_cli.errors import InputError
from holodex_cli.io.images import ImageDecodeError, decode_image, to_depth_mm, to_rgb
from holodex_cli.io.messages import to_image
from holodex_cli.io.recording import RawMessage, Recording, UndecodableTopic

log = logging.getLogger(__name__)

Crop = tuple[int, int, int, int]  # as holodex_cli.imageops.Crop (importing it loads torch)


class OddSizedFrame(ImageDecodeError):
    """A frame of another size than its camera's, which the slot cannot store: dropped like a
    corrupt frame (its ticks are left out) and counted apart."""

    reason = "odd-sized"


@dataclass
class Slot:
    """One stored image stream of a row: a camera's colour or its depth."""

    key: str  # "image:cam_1" or "depth:cam_1"
    topic: str
    kind: str  # message kind (RAW_IMAGE / COMPRESSED_IMAGE)
    depth: bool
    source_hw: tuple[int, int]
    crop: Crop | None
    size: tuple[int, int] | None  # stored (h, w) when resized

    def process(self, pixels: np.ndarray) -> np.ndarray:
        pixels = to_depth_mm(pixels) if self.depth else to_rgb(pixels)
        if tuple(pixels.shape[:2]) != self.source_hw:
            raise InputError(f"topic {self.topic}: image size changed from {self.source_hw[1]}x"
                             f"{self.source_hw[0]} to {pixels.shape[1]}x{pixels.shape[0]} within a recording")
        if not self.transforms:
            return pixels
        from holodex_cli.imageops import crop_resize  # the runtime applies the same function

        if not pixels.flags.writeable:  # a view of the message bytes; torch wants to own it
            pixels = pixels.copy()
        return crop_resize(pixels[None], self.crop, self.size, nearest=self.depth)[0]

    @property
    def transforms(self) -> bool:
        return self.crop is not None or self.size is not None


class RowAssembler:
    """Collect frames per row; ``flush(rows, {slot: (n, ...) frames})`` gets complete rows in order."""

    def __init__(self, n_rows: int, slots: list[str],
                 flush: Callable[[np.ndarray, dict[str, np.ndarray]], None],
                 spill_dir: Path, memory_limit: int = 256 << 20):
        self.n_rows = n_rows
        self.slots = list(slots)
        self._flush = flush
        self._frames: list[dict[str, object]] = [{} for _ in range(n_rows)]
        self._failed = np.zeros(n_rows, bool)
        self._next = 0
        self._memory = 0
        self._limit = memory_limit
        self._spill_dir = spill_dir
        self._spill: int | None = None  # fd of the scratch file
        self._spill_size = 0
        self.spilled_bytes = 0
        self.peak_memory = 0

    def put(self, slot: str, rows: list[int], frame: np.ndarray) -> None:
        if self._memory + frame.nbytes > self._limit:
            item: object = self._spill_frame(frame)
        else:
            item = frame
            self._memory += frame.nbytes * len(rows)
            self.peak_memory = max(self.peak_memory, self._memory)
        for r in rows:
            self._frames[r][slot] = item
        self._advance()

    def fail(self, rows: list[int]) -> None:
        """These rows cannot be completed (e.g. a corrupt frame); they are left out."""
        self._failed[rows] = True
        self._advance()

    def _spill_frame(self, frame: np.ndarray) -> tuple[int, tuple[int, ...], np.dtype]:
        if self._spill is None:
            fd, name = tempfile.mkstemp(dir=self._spill_dir, prefix=".frames.", suffix=".spill")
            os.unlink(name)  # gone when closed
            self._spill = fd
        data = np.ascontiguousarray(frame).tobytes()
        os.pwrite(self._spill, data, self._spill_size)
        offset = self._spill_size
        self._spill_size += len(data)
        self.spilled_bytes += len(data)
        return (offset, frame.shape, frame.dtype)

    def _load(self, item: object) -> np.ndarray:
        if isinstance(item, np.ndarray):
            return item
        offset, shape, dtype = item  # type: ignore[misc]
        n = int(np.prod(shape)) * np.dtype(dtype).itemsize
        return np.frombuffer(os.pread(self._spill, n, offset), dtype=dtype).reshape(shape)

    def _complete(self, r: int) -> bool:
        return len(self._frames[r]) == len(self.slots)

    def _advance(self) -> None:
        """Hand out every complete row at the front, in order (failed rows are left out)."""
        while self._next < self.n_rows and (self._failed[self._next] or self._complete(self._next)):
            r = self._next
            if not self._failed[r]:
                self._flush(np.array([r], np.int64), {s: self._load(self._frames[r][s])[None] for s in self.slots})
            self._release(r)
            self._next += 1

    def _release(self, r: int) -> None:
        for item in self._frames[r].values():
            if isinstance(item, np.ndarray):
                self._memory -= item.nbytes
        self._frames[r] = {}

    def finish(self) -> None:
        self._advance()
        if self._next < self.n_rows:
            missing = [s for s in self.slots if s not in self._frames[self._next]]
            raise InputError(f"frame for row {self._next} ({', '.join(missing)}) was not found on "
                             f"the second read; did the file change during ingest?")
        self.close()

    def close(self) -> None:
        """Release the scratch file (also when decoding stopped half-way); idempotent."""
        if self._spill is not None:
            os.close(self._spill)
            self._spill = None


def _decode(rec: Recording, slot: Slot, msg: RawMessage) -> np.ndarray:
    return slot.process(decode_image(to_image(slot.kind, rec.decode(msg))))


def decode_frames(rec: Recording, slots: Mapping[str, Slot], needs: Mapping[str, Mapping[int, list[int]]],
                  assembler: RowAssembler, *, workers: int = 2,
                  on_progress: Callable[[int], None] | None = None) -> dict[str, int]:
    """Decode the needed messages (topic -> ordinal -> rows) into ``assembler``.

    Returns the number of frames dropped per reason and slot (``"corrupt image:cam_1"``,
    ``"odd-sized image:cam_1"``: their rows are left out). Reading stops as soon as every needed
    message has been seen.
    """
    remaining = sum(len(v) for v in needs.values())
    corrupt: dict[str, int] = {}
    pending: collections.deque[tuple[Slot, list[int], Future]] = collections.deque()

    def drain_one() -> None:
        slot, rows, fut = pending.popleft()
        try:
            frame = fut.result()
        except (ImageDecodeError, UndecodableTopic) as e:
            key = f"{getattr(e, 'reason', 'corrupt')} {slot.key}"
            corrupt[key] = corrupt.get(key, 0) + 1
            if corrupt[key] == 1:
                log.warning("%s: %s: %s; the ticks using such frames are dropped", rec.path, slot.topic, e)
            assembler.fail(rows)
            return
        assembler.put(slot.key, rows, frame)

    prepare = getattr(rec, "prepare_decode", None)  # video: decode just these, in stream order
    if prepare is not None:
        prepare(needs)
    torch_threads = None
    if any(s.transforms for s in slots.values()):
        import torch

        torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)  # parallel over frames instead: per-image intra-op threads contend
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        it = rec.messages(list(needs))
        try:
            for i, m in enumerate(it):
                rows = needs[m.topic].get(m.ordinal)
                if rows is not None:
                    slot = slots[m.topic]
                    pending.append((slot, rows, pool.submit(_decode, rec, slot, m)))
                    while len(pending) > 2 * max(1, workers):
                        drain_one()
                    remaining -= 1
                if on_progress is not None and i % 256 == 0:
                    on_progress(rec.stats.bytes_read)
                if remaining == 0:
                    break
        finally:
            close = getattr(it, "close", None)
            if close:
                close()
            if torch_threads is not None:
                import torch

                torch.set_num_threads(torch_threads)
        while pending:
            drain_one()
    assembler.finish()
    return corrupt
