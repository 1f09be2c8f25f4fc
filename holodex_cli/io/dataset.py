"""The dataset store: aligned, filtered demo frames as memory-mapped arrays plus a manifest.

Layout of a dataset directory (all arrays are raw little-endian files described in the
manifest's ``arrays`` table, opened with ``np.memmap``; frame rows of all episodes are
concatenated, episode boundaries are in ``episodes``)::

    manifest.json
    states.bin        float32 (N, D)   joint positions, order = manifest["joint_names"]
    commands.bin      float32 (N, D)   commanded joint positions (only with --command)
    timestamps.bin    int64   (N,)     tick time, ns since the epoch of the recording clock
    tick_index.bin    int64   (N,)     index of the tick on the episode's --hz timeline
    episode.bin       int32   (N,)     episode number of each row
    next_index.bin    int64   (N,)     row k=skip ahead in the same episode (clamped)
    images/<cam>.bin  uint8   (N, H, W, 3)  RGB
    depth/<cam>.bin   uint16  (N, H, W)     millimetres (cameras with depth only)

Writing is streamed row by row (bounded memory) into a directory that the caller makes atomic
(see ``holodex_cli.artifacts.atomic_directory``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from holodex_cli.artefact_kinds import DATASET
from holodex_cli.artifacts import artefact_file
from holodex_cli.camera_preprocess import CameraPreprocess
from holodex_cli.errors import InputError, UsageError
from holodex_cli.vinn_core.vinn import next_rows


@dataclass
class CameraSpec:
    """One camera stream as stored: name, source topic, stored size, preprocessing applied."""

    name: str
    topic: str
    height: int
    width: int
    channel_order: str = "RGB"
    source_height: int | None = None  # size of the recorded image before crop/resize
    source_width: int | None = None
    crop: tuple[int, int, int, int] | None = None  # x, y, w, h in source pixels
    depth_topic: str | None = None  # set when depth is stored for this camera
    encoding: str | None = None  # e.g. "jpeg", "rgb8", "bgr8"

    @property
    def preprocess(self) -> CameraPreprocess:
        """How the stored frames were made from the raw images (what the runtime repeats)."""
        return CameraPreprocess.of_camera(self)


@dataclass
class EpisodeInfo:
    """One episode (one recording): its rows ``[start, stop)`` and where it came from."""

    index: int
    name: str
    start: int
    stop: int
    source: str = ""
    sha256: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        return self.stop - self.start

    @property
    def rows(self) -> np.ndarray:
        return np.arange(self.start, self.stop)


def next_indices(episodes: Sequence[EpisodeInfo], k: int, n: int | None = None) -> np.ndarray:
    """Row index ``k`` steps ahead of every row, clamped at its own episode's last row.

    Computed by ``vinn_core.vinn.next_rows`` (the one k-ahead function) over each row's episode
    position; a row outside every episode is a run of its own, so it maps to itself.
    """
    if k < 0:
        raise UsageError(f"k must be >= 0, got {k}")
    n = n if n is not None else (episodes[-1].stop if episodes else 0)
    run = -1 - np.arange(n, dtype=np.int64)  # rows outside every episode: one run each
    for i, ep in enumerate(episodes):
        run[ep.start:ep.stop] = i
    return next_rows(run, k)


def parse_index_list(text: str | None, option: str = "`episodes`") -> list[int] | None:
    """``"0-3,7"`` -> [0, 1, 2, 3, 7]; ``"none"`` or ``""`` -> []; None -> None."""
    if text is None:
        return None
    text = text.strip()
    if text.lower() in ("", "none"):
        return []
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = part.split("-", 1)
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise UsageError(f"{option} {text!r}: expected numbers and ranges like 0,2,5-9") from None
    return out


class _ArrayFile:
    """Append-only raw array file with a fixed trailing shape."""

    def __init__(self, path: Path, dtype: str, row_shape: tuple[int, ...]):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.dtype = np.dtype(dtype)
        self.row_shape = tuple(row_shape)
        self.rows = 0
        self._f = open(path, "wb")

    def append(self, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, dtype=self.dtype)
        if values.shape[1:] != self.row_shape:
            raise ValueError(f"{self.path.name}: row shape {values.shape[1:]} != {self.row_shape}")
        self._f.write(values.reshape(-1).view(np.uint8).data)  # no intermediate bytes copy
        self.rows += values.shape[0]

    def truncate(self, rows: int) -> None:
        """Drop every row from ``rows`` on (appending continues there)."""
        row_bytes = self.dtype.itemsize * int(np.prod(self.row_shape, dtype=np.int64))
        self._f.flush()
        self._f.truncate(rows * row_bytes)
        self._f.seek(rows * row_bytes)
        self.rows = rows

    def close(self) -> dict[str, Any]:
        self._f.close()
        return {"dtype": self.dtype.str, "shape": [self.rows, *self.row_shape]}


class DatasetWriter:
    """Stream episodes into a (temporary) dataset directory; ``close`` writes the manifest.

    Usage::

        w = DatasetWriter(tmp, cameras, joint_names, skip=1, hz=5.0, has_commands=False)
        w.begin_episode("ep0", source=..., sha256=..., metadata={...})
        w.append(images={"cam_1": (n,H,W,3) uint8}, states=(n,D), timestamps=(n,), tick_index=(n,))
        w.end_episode(stats={...})      # or w.discard_episode(): its rows are taken back
        manifest = w.close(extra={...})
    """

    def __init__(self, directory: str | Path, cameras: Sequence[CameraSpec],
                 joint_names: Sequence[str], *, skip: int = 1, hz: float = 5.0,
                 has_commands: bool = False):
        self.dir = Path(directory)
        self.cameras = list(cameras)
        self.joint_names = list(joint_names)
        self.skip = int(skip)
        self.hz = float(hz)
        d = len(self.joint_names)
        self._files: dict[str, _ArrayFile] = {
            "states": _ArrayFile(self.dir / "states.bin", "<f4", (d,)),
            "timestamps": _ArrayFile(self.dir / "timestamps.bin", "<i8", ()),
            "tick_index": _ArrayFile(self.dir / "tick_index.bin", "<i8", ()),
            "episode": _ArrayFile(self.dir / "episode.bin", "<i4", ()),
        }
        if has_commands:
            self._files["commands"] = _ArrayFile(self.dir / "commands.bin", "<f4", (d,))
        for cam in self.cameras:
            self._files[f"images/{cam.name}"] = _ArrayFile(
                self.dir / "images" / f"{cam.name}.bin", "u1", (cam.height, cam.width, 3))
            if cam.depth_topic:
                self._files[f"depth/{cam.name}"] = _ArrayFile(
                    self.dir / "depth" / f"{cam.name}.bin", "<u2", (cam.height, cam.width))
        self.episodes: list[EpisodeInfo] = []
        self._current: EpisodeInfo | None = None
        self._rows = 0

    def begin_episode(self, name: str, *, source: str = "", sha256: str = "",
                      metadata: Mapping[str, Any] | None = None) -> None:
        if self._current is not None:
            raise RuntimeError("begin_episode called twice without end_episode")
        self._current = EpisodeInfo(index=len(self.episodes), name=name, start=self._rows,
                                    stop=self._rows, source=source, sha256=sha256,
                                    metadata=dict(metadata or {}))

    def append(self, *, images: Mapping[str, np.ndarray], states: np.ndarray,
               timestamps: np.ndarray, tick_index: np.ndarray,
               commands: np.ndarray | None = None,
               depth: Mapping[str, np.ndarray] | None = None) -> None:
        """Append ``n`` rows to the current episode (every stored stream must be given)."""
        ep = self._current
        if ep is None:
            raise RuntimeError("append called outside an episode")
        with np.errstate(over="ignore"):  # an overflow to inf is refused just below
            states = np.asarray(states, dtype=np.float32).reshape(-1, len(self.joint_names))
        n = states.shape[0]
        for what, values in (("joint states", states), ("commands", commands)):
            with np.errstate(over="ignore"):
                finite = values is None or np.isfinite(np.asarray(values, np.float32)).all()
            if not finite:
                raise InputError(f"episode {ep.name}: non-finite {what} (NaN, inf, or beyond "
                                 f"float32) would be stored; drop those rows first", path=ep.source)
        self._files["states"].append(states)
        self._files["timestamps"].append(np.asarray(timestamps, np.int64).reshape(n))
        self._files["tick_index"].append(np.asarray(tick_index, np.int64).reshape(n))
        self._files["episode"].append(np.full(n, ep.index, np.int32))
        if "commands" in self._files:
            if commands is None:
                raise ValueError("this dataset stores commands; append(commands=...) is required")
            self._files["commands"].append(np.asarray(commands, np.float32).reshape(states.shape))
        for cam in self.cameras:
            self._files[f"images/{cam.name}"].append(np.asarray(images[cam.name]).reshape(
                n, cam.height, cam.width, 3))
            if cam.depth_topic:
                if depth is None or cam.name not in depth:
                    raise ValueError(f"camera {cam.name} stores depth; append(depth=...) is required")
                self._files[f"depth/{cam.name}"].append(
                    np.asarray(depth[cam.name]).reshape(n, cam.height, cam.width))
        self._rows += n
        ep.stop = self._rows

    def end_episode(self, stats: Mapping[str, Any] | None = None) -> EpisodeInfo:
        ep = self._current
        if ep is None:
            raise RuntimeError("end_episode called outside an episode")
        ep.stats = dict(stats or {})
        self._current = None
        if ep.length == 0:
            return ep  # nothing was stored; not an episode
        self.episodes.append(ep)
        return ep

    def discard_episode(self) -> None:
        """Take back the current episode and every row it appended (it turned out unusable
        half-way); the next episode starts where it started. No-op outside an episode."""
        ep = self._current
        if ep is None:
            return
        for f in self._files.values():
            f.truncate(ep.start)
        self._rows = ep.start
        self._current = None

    def close(self, **extra: Any) -> dict[str, Any]:
        """Finish the arrays and write the manifest (``extra`` fields are added to it)."""
        if self._current is not None:
            raise RuntimeError("close called inside an episode")
        nxt = _ArrayFile(self.dir / "next_index.bin", "<i8", ())
        nxt.append(next_indices(self.episodes, self.skip, self._rows))
        arrays = {name: {"file": f.path.relative_to(self.dir).as_posix(), **f.close()}
                  for name, f in self._files.items()}
        arrays["next_index"] = {"file": "next_index.bin", **nxt.close()}
        return DATASET.write_manifest(
            self.dir,
            num_frames=self._rows,
            num_episodes=len(self.episodes),
            hz=self.hz,
            skip=self.skip,
            joint_names=self.joint_names,
            cameras=[dataclasses.asdict(c) for c in self.cameras],
            episodes=[dataclasses.asdict(e) for e in self.episodes],
            arrays=arrays,
            **extra,
        )


class Dataset:
    """Read access to a dataset directory; arrays are memory-mapped, nothing is decoded."""

    def __init__(self, path: str | Path, manifest: dict[str, Any]):
        self.path = Path(path)
        self.manifest = manifest
        self.joint_names: list[str] = list(manifest["joint_names"])
        self.skip: int = int(manifest["skip"])
        self.hz: float = float(manifest["hz"])
        self.camera_specs: dict[str, CameraSpec] = {
            c["name"]: CameraSpec(**{**c, "crop": tuple(c["crop"]) if c.get("crop") else None})
            for c in manifest["cameras"]}
        self.episodes: list[EpisodeInfo] = [EpisodeInfo(**e) for e in manifest["episodes"]]
        self._cache: dict[str, np.ndarray] = {}

    @classmethod
    def open(cls, path: str | Path) -> "Dataset":
        manifest = DATASET.read_manifest(path)
        ds = cls(path, manifest)
        for name, spec in manifest["arrays"].items():
            f = artefact_file(ds.path, spec["file"], what="dataset", fix="re-run ingest")
            if np.dtype(spec["dtype"]).hasobject:
                raise InputError(f"array {name} has dtype {spec['dtype']}; datasets hold plain "
                                 f"numbers only, re-run ingest", path=ds.path)
            expected = int(np.prod(spec["shape"])) * np.dtype(spec["dtype"]).itemsize
            if not f.is_file():
                raise InputError(f"dataset is missing {spec['file']}", path=ds.path)
            if f.stat().st_size != expected:
                raise InputError(f"{spec['file']} has {f.stat().st_size} bytes, manifest says "
                                 f"{expected}; the dataset is damaged, re-run ingest", path=ds.path)
        return ds

    def __getstate__(self) -> dict[str, Any]:  # memmaps are reopened in worker processes
        return {"path": self.path, "manifest": self.manifest}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["path"], state["manifest"])

    def _array(self, name: str) -> np.ndarray:
        if name not in self._cache:
            spec = self.manifest["arrays"].get(name)
            if spec is None:
                raise KeyError(name)
            shape = tuple(spec["shape"])
            if shape[0] == 0:
                arr = np.zeros(shape, dtype=spec["dtype"])
            else:
                arr = np.memmap(artefact_file(self.path, spec["file"], what="dataset",
                                              fix="re-run ingest"), dtype=spec["dtype"], mode="r", shape=shape)
            self._cache[name] = arr
        return self._cache[name]

    # -- sizes -----------------------------------------------------------------------------
    @property
    def num_frames(self) -> int:
        return int(self.manifest["num_frames"])

    def __len__(self) -> int:
        return self.num_frames

    @property
    def cameras(self) -> list[str]:
        return list(self.camera_specs)

    @property
    def state_dim(self) -> int:
        return len(self.joint_names)

    def image_shape(self, camera: str) -> tuple[int, int, int]:
        spec = self.camera(camera)
        return (spec.height, spec.width, 3)

    def camera(self, name: str) -> CameraSpec:
        if name not in self.camera_specs:
            raise UsageError(f"dataset has no camera {name!r}; cameras: {', '.join(self.cameras)}",
                             path=self.path)
        return self.camera_specs[name]

    # -- arrays ----------------------------------------------------------------------------
    def images(self, camera: str) -> np.ndarray:
        """(N, H, W, 3) uint8 RGB frames of one camera, memory-mapped."""
        self.camera(camera)
        return self._array(f"images/{camera}")

    def depth(self, camera: str) -> np.ndarray | None:
        """(N, H, W) uint16 depth in millimetres, or None when the camera has no depth."""
        self.camera(camera)
        return self._array(f"depth/{camera}") if f"depth/{camera}" in self.manifest["arrays"] else None

    @property
    def states(self) -> np.ndarray:
        return self._array("states")

    @property
    def commands(self) -> np.ndarray | None:
        return self._array("commands") if "commands" in self.manifest["arrays"] else None

    @property
    def timestamps(self) -> np.ndarray:
        return self._array("timestamps")

    @property
    def tick_index(self) -> np.ndarray:
        return self._array("tick_index")

    @property
    def episode_index(self) -> np.ndarray:
        return self._array("episode")

    def next_indices(self, k: int | None = None) -> np.ndarray:
        """Row ``k`` ahead of each row in its own episode (default: the dataset's skip)."""
        if k is None or k == self.skip:
            return self._array("next_index")
        return next_indices(self.episodes, k, self.num_frames)

    def rows(self, episodes: Iterable[int] | None = None) -> np.ndarray:
        """Row indices of the given episode numbers (all rows when None)."""
        if episodes is None:
            return np.arange(self.num_frames)
        eps = list(episodes)
        known = {e.index for e in self.episodes}
        missing = [e for e in eps if e not in known]
        if missing:
            raise UsageError(f"dataset has no episode(s) {missing}; it has {len(self.episodes)} "
                             f"(0..{len(self.episodes) - 1})", path=self.path)
        by_index = {e.index: e for e in self.episodes}
        if not eps:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([by_index[e].rows for e in eps])

    def size_on_disk(self) -> int:
        return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())
