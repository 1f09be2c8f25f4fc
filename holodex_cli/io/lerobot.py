"""LeRobot datasets (format v3): what both directions share.

A LeRobot v3 dataset is a folder with ``meta/info.json`` (format version, fps, features),
``meta/episodes/``, ``meta/tasks.parquet``, ``data/`` (parquet) and ``videos/`` (MP4) or images
inside the parquet. It is written and read through the ``lerobot`` package's own dataset class
(the optional extra ``holodex-vinn[lerobot]``), imported only by the functions that need it and
always offline (no hub access). ``read_info`` checks the layout with plain JSON first, so a
folder that is not a LeRobot dataset, or of another format version, fails with one clear line
and without importing lerobot (whose loader would otherwise try to download what is missing).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from holodex_cli.errors import FormatVersionError, InputError, UsageError
from holodex_cli.extras import install_hint

log = logging.getLogger(__name__)

INFO = "meta/info.json"
HOLODEX_META = "meta/holodex.json"  # what holodex adds to a dataset it writes (lerobot ignores it)
IMAGE_PREFIX = "observation.images."
STATE_KEY = "observation.state"
DEFAULT_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
SUPPORTED_MAJOR = 3
REPO_ID = "local/holodex"  # lerobot wants a hub-style id; with ``root`` given it is only a label
EXTRA = install_hint("lerobot")
_NUMERIC = ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8", "uint16",
            "uint32", "uint64", "bool")


@dataclass
class ImageFeature:
    key: str
    height: int
    width: int
    channels: int
    channel_first: bool
    video: bool


@dataclass
class LeRobotInfo:
    """``meta/info.json`` of a LeRobot dataset, checked."""

    path: Path
    info: dict[str, Any]
    version: str
    fps: int
    total_episodes: int
    images: dict[str, ImageFeature] = field(default_factory=dict)
    vectors: dict[str, list[str]] = field(default_factory=dict)  # key -> element names

    @property
    def holodex(self) -> dict[str, Any]:
        """``meta/holodex.json`` when holodex wrote the dataset, else {}."""
        p = self.path / HOLODEX_META
        try:
            return json.loads(p.read_text())
        except (OSError, ValueError):
            return {}


def is_lerobot_dir(path: Path) -> bool:
    return path.is_dir() and (path / "meta").is_dir() and ((path / INFO).exists() or (path / "data").is_dir())


def _names(feature: dict[str, Any], size: int, key: str) -> list[str]:
    names = feature.get("names")
    if isinstance(names, dict):  # {"motors": [...]} and the like
        names = [n for v in names.values() for n in (v if isinstance(v, list) else [v])]
    if isinstance(names, list) and len(names) == size and all(isinstance(n, str) for n in names):
        if len(set(names)) == size:
            return list(names)
    return [f"{key}.{i}" for i in range(size)]


def _image(key: str, ft: dict[str, Any], shape: list[int]) -> ImageFeature | None:
    if len(shape) != 3:
        return None
    names = [str(n).lower() for n in (ft.get("names") or [])]
    first = names[:1] in (["channels"], ["channel"], ["c"]) or (
        not names and shape[0] in (1, 3) and shape[2] not in (1, 3))
    c, h, w = shape if first else (shape[2], shape[0], shape[1])
    if c not in (1, 3):
        return None
    return ImageFeature(key, int(h), int(w), int(c), first, ft.get("dtype") == "video")


def read_info(path: str | Path) -> LeRobotInfo:
    """The checked ``meta/info.json`` of the LeRobot dataset at ``path`` (InputError naming the
    file when it is not one, FormatVersionError for another major version)."""
    path = Path(path)
    info_path = path / INFO
    if not info_path.is_file():
        raise InputError(f"not a LeRobot dataset: {INFO} is missing", path=path)
    try:
        info = json.loads(info_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"not a LeRobot dataset: the file is not readable JSON ({e})", path=info_path) from None
    if not isinstance(info, dict) or not isinstance(info.get("codebase_version"), str):
        raise InputError("not a LeRobot dataset: no codebase_version", path=info_path)
    version = info["codebase_version"]
    major = version.lstrip("vV").split(".")[0]
    if major != str(SUPPORTED_MAJOR):
        raise FormatVersionError(f"LeRobot dataset format {version} is not supported (v{SUPPORTED_MAJOR}.x "
                                 f"is); convert it with lerobot's own converter first "
                                 f"(lerobot/datasets/v30/convert_dataset_v21_to_v30.py)", path=info_path)
    fps, features = info.get("fps"), info.get("features")
    if not isinstance(fps, (int, float)) or fps <= 0 or not isinstance(features, dict):
        raise InputError("not a LeRobot dataset: fps and features are missing or invalid", path=info_path)
    out = LeRobotInfo(path, info, version, int(fps), int(info.get("total_episodes") or 0))
    for key, ft in features.items():
        if key in DEFAULT_KEYS:
            continue
        dtype = ft.get("dtype") if isinstance(ft, dict) else None
        shape = ft.get("shape") if isinstance(ft, dict) else None
        shape = list(shape) if isinstance(shape, (list, tuple)) else []
        if dtype in ("image", "video") and (img := _image(key, ft, shape)) is not None:
            out.images[key] = img
        elif dtype in _NUMERIC and len(shape) == 1 and shape[0] >= 1:
            out.vectors[key] = _names(ft, int(shape[0]), key)
        else:
            raise InputError(f"feature {key!r} ({dtype} of shape {shape}) is neither an image/video "
                             f"(H x W x 1 or 3) nor a vector; holodex reads only those", path=info_path)
    if out.total_episodes < 1:
        raise InputError("the LeRobot dataset has no episodes", path=info_path)
    return out


def import_lerobot() -> Any:
    """``lerobot.datasets.lerobot_dataset``, offline; UsageError naming the extra when missing."""
    os.environ["HF_HUB_OFFLINE"] = "1"  # never the hub: everything is local (--out, the source)
    os.environ["HF_DATASETS_OFFLINE"] = "1"
    # lerobot decodes with torchvision's PyAV reader, which warns about its own deprecation
    warnings.filterwarnings("ignore", message=r"The video decoding and encoding capabilities of torchvision")
    try:
        from lerobot.datasets import lerobot_dataset
    except ImportError as e:
        raise UsageError(f"LeRobot datasets need the optional lerobot package: {EXTRA} ({e})") from None
    return lerobot_dataset


@contextlib.contextmanager
def lerobot_scratch(scratch: Path | None) -> Iterator[Any]:
    """lerobot imported, with the ``datasets`` arrow cache it fills while reading parquet kept in
    ``scratch`` (inside the command's --out; a temporary folder when None) and removed after."""
    lrd = import_lerobot()
    import datasets.config

    own = scratch is None
    root = Path(tempfile.mkdtemp(prefix="holodex-lerobot-")) if own else Path(scratch)
    cache = root if own else Path(tempfile.mkdtemp(prefix=".hf-cache.", dir=root))
    old = datasets.config.HF_DATASETS_CACHE
    datasets.config.HF_DATASETS_CACHE = cache
    bars = datasets.utils.logging.is_progress_bar_enabled()
    datasets.utils.logging.disable_progress_bar()  # holodex shows its own progress
    quiet_ffmpeg()
    try:
        yield lrd
    finally:
        datasets.config.HF_DATASETS_CACHE = old
        if bars:
            datasets.utils.logging.enable_progress_bar()
        shutil.rmtree(cache, ignore_errors=True)


def quiet_ffmpeg() -> None:
    """FFmpeg's own log (lerobot's encoder hands it back its stderr callback): errors only."""
    with contextlib.suppress(Exception):
        import av.logging

        av.logging.set_level(av.logging.ERROR)
        if hasattr(av.logging, "set_libav_level"):  # FFmpeg's native callback (PyAV >= 14)
            av.logging.set_libav_level(av.logging.ERROR)
