"""A LeRobot v3 dataset as ingest sources: each of its episodes reads like one recording.

Every image/video feature (``observation.images.<camera>``) is a raw image topic and every
vector feature a joint state topic (its ``names`` are the joints), so cameras and the state
are chosen as for any recording: automatically when unambiguous, else with ``--camera-topic`` and
``--state`` naming the features. ``action`` features are listed but not read (holodex derives
its actions from the states, as for every source). Frame ``k`` is stamped at ``k / fps`` on a
nanosecond grid (``round(1e9 / fps)`` apart, the grid ingest's ticks use, so ``--hz`` equal to
the dataset's fps, or a divisor of it, takes every frame exactly), plus the episode's start on
the recording clock when holodex wrote the dataset (``meta/holodex.json``), else 0. A frame
whose ``timestamp`` is off that grid by more than lerobot's tolerance keeps its own timestamp.

Reading goes through ``lerobot``'s ``LeRobotDataset`` (one episode at a time); pixels are read
only in the decode pass, for the kept ticks.
"""

from __future__ import annotations

import contextlib
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Collection, Iterator

import numpy as np

from holodex_cli.errors import InputError
from holodex_cli.io.lerobot import (IMAGE_PREFIX, REPO_ID, LeRobotInfo, is_lerobot_dir, lerobot_scratch,
                                    read_info)
from holodex_cli.io.messages import JOINT_STATE, RAW_IMAGE
from holodex_cli.io.recording import RawMessage, Recording, TopicInfo, UndecodableTopic

if TYPE_CHECKING:
    from holodex_cli.io.sources import Source
    from holodex_cli.io.video_config import VideoConfig

TOLERANCE_S = 1e-4  # lerobot's own tolerance between a timestamp and frame_index / fps
_ORDINAL = struct.Struct("<q")
S = 1_000_000_000


class LeRobotTopicInfo(TopicInfo):
    """A LeRobot feature read as a topic (``role``: RAW_IMAGE, JOINT_STATE, or None: not read)."""

    def __init__(self, name: str, type: str, count: int, role: str | None):
        super().__init__(name, type, "lerobot", count)
        self.role = role

    @property
    def kind(self) -> str | None:
        return self.role


@dataclass
class _Pixels:
    """A decode-pass image message's payload: the frame, already read through lerobot."""

    rgb: np.ndarray


def episode_names(info: LeRobotInfo) -> list[str]:
    """A name per episode: holodex's own when it wrote the dataset, else ``<folder>_ep<i>``."""
    named = {int(e["index"]): str(e["name"]) for e in info.holodex.get("episodes", [])
             if isinstance(e, dict) and "index" in e and "name" in e}
    return [named.get(i, f"{info.path.name}_ep{i}") for i in range(info.total_episodes)]


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // S, "nanosec": ns % S}


def _to_hwc_uint8(t: Any) -> np.ndarray:
    """lerobot's (C, H, W) float [0, 1] frame -> (H, W, C) uint8 (exact for 8-bit sources)."""
    a = t.numpy() if hasattr(t, "numpy") else np.asarray(t)
    a = np.asarray(a)
    if a.dtype != np.uint8:
        a = np.clip(np.rint(a.astype(np.float32) * 255.0), 0, 255).astype(np.uint8)
    if a.ndim == 3:  # lerobot hands frames out channel-first
        a = a.transpose(1, 2, 0)
        if a.shape[2] == 1:
            a = a[..., 0]
    return np.ascontiguousarray(a)


def _matrix(column: Any, n: int) -> np.ndarray:
    a = np.asarray(column)
    if a.dtype == object:
        a = np.stack([np.asarray(v, np.float64).reshape(-1) for v in a])
    return np.asarray(a, np.float64).reshape(n, -1)


class LeRobotRecording(Recording):
    """Episode ``episode`` of the LeRobot dataset at ``path`` (see the module doc)."""

    format = "lerobot"

    def __init__(self, path: Path, episode: int, *, scratch: Path | None = None, salvage: bool = False):
        super().__init__(path, salvage=salvage)
        self.info = read_info(path)
        self.episode = int(episode)
        self._stack = contextlib.ExitStack()
        self._plan: dict[str, set[int]] | None = None
        try:
            lrd = self._stack.enter_context(lerobot_scratch(scratch))
            try:
                self.ds = lrd.LeRobotDataset(REPO_ID, root=self.path, episodes=[self.episode],
                                             video_backend="pyav")
                keys = ["timestamp", "frame_index", *self.info.vectors]
                columns = self.ds.hf_dataset.with_format("numpy", columns=keys)[:]
                tasks = list(self.ds.meta.episodes[self.episode].get("tasks") or [])
                self._files = self._episode_files()
            except InputError:
                raise
            except Exception as e:  # noqa: BLE001 - lerobot and pyarrow raise anything
                raise InputError(f"lerobot cannot read episode {self.episode}: {type(e).__name__}: "
                                 f"{str(e).splitlines()[0] if str(e) else ''}".rstrip(": "),
                                 path=self.path) from None
        except BaseException:
            self._stack.close()
            raise
        self.tasks = [str(t) for t in tasks]
        self.n = len(columns["timestamp"])
        if self.n == 0:
            self._stack.close()
            raise InputError(f"episode {self.episode} has no frames", path=self.path)
        self._values = {k: _matrix(columns[k], self.n) for k in self.info.vectors}
        self.times = self._frame_times(np.asarray(columns["timestamp"], np.float64).reshape(-1),
                                       np.asarray(columns["frame_index"], np.int64).reshape(-1))
        self._size = sum(f.stat().st_size for f in self._files if f.exists())

    # -- what is in it -------------------------------------------------------------------------
    def _episode_files(self) -> list[Path]:
        meta = self.ds.meta
        files = [self.path / meta.get_data_file_path(self.episode)]
        files += [self.path / meta.get_video_file_path(self.episode, k) for k in meta.video_keys]
        return files

    def _frame_times(self, ts: np.ndarray, frame_index: np.ndarray) -> np.ndarray:
        fps = self.info.fps
        start = 0
        for e in self.info.holodex.get("episodes", []):
            if isinstance(e, dict) and e.get("index") == self.episode and isinstance(e.get("start_ns"), int):
                start = e["start_ns"]
        on_grid = np.abs(ts - frame_index / fps) <= TOLERANCE_S
        grid = frame_index * int(round(S / fps))
        own = np.rint(ts * S).astype(np.int64)
        return start + np.where(on_grid, grid, own).astype(np.int64)

    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for key, img in self.info.images.items():
            kind = "video" if img.video else "image"
            out[key] = LeRobotTopicInfo(key, f"lerobot {kind} {img.width}x{img.height}x{img.channels}",
                                        self.n, RAW_IMAGE)
        for key, names in self.info.vectors.items():
            dtype = self.info.info["features"][key].get("dtype")
            role = None if key == "action" or key.startswith("action.") else JOINT_STATE
            out[key] = LeRobotTopicInfo(key, f"lerobot vector {dtype}[{len(names)}]", self.n, role)
        return out

    def metadata(self) -> dict[str, dict[str, str]]:
        return {"lerobot": {"dataset": str(self.path.resolve()), "episode_index": str(self.episode),
                            "task": self.tasks[0] if self.tasks else "", "tasks": json.dumps(self.tasks),
                            "fps": str(self.info.fps), "codebase_version": self.info.version}}

    @property
    def size_bytes(self) -> int:
        return self._size

    @property
    def files(self) -> list[Path]:
        return list(self._files)

    # -- reading -------------------------------------------------------------------------------
    def prepare_decode(self, needs: dict[str, Collection[int]]) -> None:
        """The next ``messages`` pass carries the pixels of these frames (topic -> ordinals)."""
        self._plan = {t: set(o) for t, o in needs.items() if t in self.info.images}

    def _frame(self, k: int) -> dict[str, np.ndarray]:
        try:
            item = self.ds[k]
        except Exception as e:  # noqa: BLE001
            raise UndecodableTopic(f"frame {k} of episode {self.episode} cannot be read: "
                                   f"{type(e).__name__}: {e}") from None
        return {key: _to_hwc_uint8(item[key]) for key in self.info.images if key in item}

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        plan, self._plan = self._plan, None
        topics = [t for t in self.topics() if t in set(topics)]
        for k in range(self.n):
            pixels: dict[str, np.ndarray] = {}
            if plan and any(k in plan.get(t, ()) for t in topics):
                try:
                    pixels = self._frame(k)
                except UndecodableTopic:
                    pixels = {}
            t_ns = int(self.times[k])
            for t in topics:
                if plan and k in plan.get(t, ()) and t in pixels:
                    data: Any = _Pixels(pixels[t])
                else:
                    data = _ORDINAL.pack(k)
                yield RawMessage(t, t_ns, k, data)
            self.stats.count(len(topics))
            self.stats.bytes_read = self._size * (k + 1) // self.n

    def _make_decoder(self, topic: str) -> Callable[[bytes], Any]:
        infos = self.topics()
        if topic not in infos:
            raise UndecodableTopic(f"no feature {topic}")
        if topic in self.info.images:
            def stamp(data: bytes) -> dict[str, Any]:
                k = _ORDINAL.unpack(data[:8])[0]
                return {"header": {"stamp": _time(int(self.times[k]))}}
            return stamp
        values, names = self._values[topic], self.info.vectors[topic]

        def joints(data: bytes) -> dict[str, Any]:
            k = _ORDINAL.unpack(data[:8])[0]
            return {"header": {"stamp": _time(int(self.times[k]))}, "name": names, "position": values[k]}
        return joints

    def decode(self, msg: RawMessage) -> Any:
        if isinstance(msg.data, _Pixels):
            rgb, msg.data = msg.data.rgb, b""  # type: ignore[assignment]  (free it once converted)
            return self._raw_image(rgb, int(msg.log_time))
        if msg.topic in self.info.images:  # outside the decode pass (probes): read this frame
            k = _ORDINAL.unpack(bytes(msg.data)[:8])[0]
            rgb = self._frame(k).get(msg.topic)
            if rgb is None:
                raise UndecodableTopic(f"frame {k} has no {msg.topic}")
            return self._raw_image(rgb, int(msg.log_time))
        return super().decode(msg)

    @staticmethod
    def _raw_image(pixels: np.ndarray, stamp: int) -> dict[str, Any]:
        h, w = pixels.shape[:2]
        c = pixels.shape[2] if pixels.ndim == 3 else 1
        return {"header": {"stamp": _time(stamp)}, "width": w, "height": h,
                "encoding": "rgb8" if c == 3 else "mono8", "step": c * w, "data": pixels}

    def close(self) -> None:
        self._stack.close()


def open_source(source: "Source", *, salvage: bool = False, video: "VideoConfig | None" = None,
                scratch: Path | None = None) -> Recording:
    """The reader registry's opener (``io.sources.READERS``): one episode of a LeRobot v3 dataset
    (its videos are its own image topics; ``video`` does not apply)."""
    return LeRobotRecording(source.path, source.episode or 0, scratch=scratch, salvage=salvage)


def detect(path: Path, *, entry: bool = False) -> "list[Source] | None":
    """A LeRobot v3 dataset folder (``meta/``): one source per episode, its meta/info.json checked.

    Named on the command line only; a dataset inside a folder of recordings is not one of them.
    """
    from holodex_cli.io.sources import Source

    if entry or not is_lerobot_dir(path):
        return None
    info = read_info(path)
    return [Source(path, "lerobot", [], name, episode=i) for i, name in enumerate(episode_names(info))]

