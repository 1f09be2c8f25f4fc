"""``holodex export-dataset --format lerobot``: a holodex dataset -> a LeRobot v3 dataset.

Written through ``lerobot``'s own writer (``LeRobotDataset.create`` + ``add_frame`` /
``save_episode`` / ``finalize``), offline, into an atomic directory. Per frame:

* ``observation.images.<camera>``: the stored RGB frames, as MP4 (``video=True``, lerobot's
  encoder, codec ``vcodec``) or as lossless PNG images inside the parquet (``video=False``);
* ``observation.state``: the joint state, the joint names kept as the feature's ``names``;
* ``action``: ``auto`` (default): ``command`` where the dataset has commanded targets, else
  ``next``; ``next``: the state of the next exported frame of the same episode,
  s[t+1] (its own state on the last frame), as absolute joint targets; ``command``: the
  commanded joint target in effect at the next exported frame, c[t+1] (a dataset ingested with a
  command topic; the teacher's targets lead the measured state, and press into what the hand
  holds where the state stops at its surface); ``delta``: holodex's own action s[t+k] - s[t]
  with k = ``skip`` (default: the dataset's frame-skip), clamped at the episode's end; ``both``:
  ``action`` is ``next`` and ``action.delta`` holds the delta.

``image_size`` (optional) resizes every camera's frames to that square size (antialiased, as
the encoders' frames are) for a policy that takes its images as stored (LeRobot's ACT).

Each holodex episode is one LeRobot episode, with its task string (``task``; else the task it
came with from a LeRobot dataset; else the dataset folder's name). ``fps`` defaults to the
dataset's rate; a lower fps that divides it keeps every (hz / fps)-th tick. LeRobot timestamps
are frame_index / fps (what its video decoding needs); each episode's start on the recording
clock, its name and source, and the tick of every frame are kept in ``meta/holodex.json``
(lerobot ignores that file; ``holodex ingest`` of the result uses it).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from holodex_cli.artifacts import atomic_directory, check_output_path
from holodex_cli.errors import UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.io.lerobot import HOLODEX_META, IMAGE_PREFIX, REPO_ID, STATE_KEY, import_lerobot, lerobot_scratch, quiet_ffmpeg
from holodex_cli.progress import ProgressFactory, null_progress

log = logging.getLogger(__name__)

ACTIONS = ("auto", "next", "command", "delta", "both")


def _fps(hz: float, fps: int | None) -> tuple[int, int]:
    """(fps, step): the LeRobot rate and every how many ticks a frame is kept."""
    if fps is None:
        if abs(hz - round(hz)) > 1e-9 or round(hz) < 1:
            raise UsageError(f"the dataset runs at {hz:g} Hz and LeRobot needs a whole fps; pass `fps` N "
                             f"(a divisor of {hz:g})")
        return int(round(hz)), 1
    if fps < 1:
        raise UsageError(f"`fps` must be >= 1, got {fps}")
    step = hz / fps
    if abs(step - round(step)) > 1e-9 or round(step) < 1:
        raise UsageError(f"`fps` {fps} does not divide the dataset's {hz:g} Hz; choose {hz:g} or a "
                         f"rate that keeps every n-th tick")
    return fps, int(round(step))


def _features(ds: Dataset, video: bool, action: str, image_size: int | None = None
              ) -> dict[str, dict[str, Any]]:
    feats: dict[str, dict[str, Any]] = {}
    for cam in ds.cameras:
        h, w, c = ds.image_shape(cam)
        if image_size is not None:
            h = w = int(image_size)
        feats[IMAGE_PREFIX + cam] = {"dtype": "video" if video else "image", "shape": (h, w, c),
                                     "names": ["height", "width", "channels"]}
    d = ds.state_dim
    feats[STATE_KEY] = {"dtype": "float32", "shape": (d,), "names": list(ds.joint_names)}
    feats["action"] = {"dtype": "float32", "shape": (d,), "names": list(ds.joint_names)}
    if action == "both":
        feats["action.delta"] = {"dtype": "float32", "shape": (d,), "names": list(ds.joint_names)}
    return feats


def _task(ds: Dataset, ep: Any, task: str | None) -> str:
    if task:
        return task
    came = (ep.metadata or {}).get("lerobot", {})
    if isinstance(came, dict) and came.get("task"):
        return str(came["task"])
    return ds.path.resolve().name


def resolve_action(action: str, ds: Dataset) -> str:
    """``auto`` -> ``command`` where ``ds`` has commanded targets, else ``next``; ``command`` on a
    dataset without them is refused."""
    if action == "auto":
        return "command" if ds.commands is not None else "next"
    if action == "command" and ds.commands is None:
        raise UsageError("`action` command needs commanded targets, and this dataset was ingested "
                         "without a command topic; use next (the next frame's state) or auto",
                         path=ds.path)
    return action


def export_lerobot(dataset: str | Path, out: str | Path, *, fps: int | None = None, video: bool = True,
                   action: str = "auto", skip: int | None = None, task: str | None = None,
                   vcodec: str = "h264", overwrite: bool = False, image_size: int | None = None,
                   episodes: Sequence[int] | None = None,
                   progress: ProgressFactory = null_progress) -> dict[str, Any]:
    """Write the holodex dataset at ``dataset`` as a LeRobot v3 dataset at ``out`` (module doc);
    returns a summary. ``episodes``: only these holodex episodes (by index), in the dataset's order."""
    if action not in ACTIONS:
        raise UsageError(f"`action` must be one of {', '.join(ACTIONS)}, got {action!r}")
    if skip is not None and skip < 1:
        raise UsageError(f"`skip` must be >= 1, got {skip}")
    if image_size is not None and not 16 <= image_size <= 1024:
        raise UsageError(f"`image_size` must be within 16..1024, got {image_size}")
    out = check_output_path(out)
    ds = Dataset.open(dataset)
    action = resolve_action(action, ds)
    rate, step = _fps(ds.hz, fps)
    chosen = list(ds.episodes)
    if episodes is not None:
        known = {e.index for e in ds.episodes}
        missing = sorted(set(episodes) - known)
        if missing:
            raise UsageError(f"`episodes` {missing} are not in the dataset (it has {len(known)})", path=ds.path)
        chosen = [e for e in ds.episodes if e.index in set(episodes)]
    k = skip if skip is not None else max(1, ds.skip)
    feats = _features(ds, video, action, image_size)
    states_all = ds.states
    commands_all = ds.commands
    ticks_all, stamps_all = ds.tick_index, ds.timestamps
    episodes_meta: list[dict[str, Any]] = []
    frames = 0
    with atomic_directory(out, overwrite, inputs=[dataset]) as tmp:
        lrd = import_lerobot()
        os.rmdir(tmp)  # lerobot creates its root itself (and refuses an existing one)
        try:
            writer = lrd.LeRobotDataset.create(REPO_ID, fps=rate, features=feats, root=tmp,
                                               use_videos=video, vcodec=vcodec, encoder_threads=1,
                                               image_writer_threads=0)
        except ValueError as e:  # e.g. an encoder this lerobot/PyAV does not have
            raise UsageError(f"lerobot refused the dataset: {str(e).splitlines()[0]} (`vcodec` {vcodec})") from None
        with lerobot_scratch(tmp):  # (its parquet cache inside --out, removed at the end)
            try:
                with progress("export", total=len(chosen), unit="episodes") as bar:
                    for ep in chosen:
                        rows = ep.rows
                        rows = rows[(ticks_all[rows] - ticks_all[rows[0]]) % step == 0]
                        n = len(rows)
                        s = np.asarray(states_all[rows], np.float32)
                        nxt = s[np.minimum(np.arange(n) + 1, n - 1)]
                        if action == "command":
                            nxt = np.asarray(commands_all[rows], np.float32)[np.minimum(np.arange(n) + 1, n - 1)]
                        delta = s[np.minimum(np.arange(n) + k, n - 1)] - s
                        text = _task(ds, ep, task)
                        images = {cam: ds.images(cam) for cam in ds.cameras}
                        for i, r in enumerate(rows.tolist()):
                            frame: dict[str, Any] = {IMAGE_PREFIX + cam: _sized(images[cam][r], image_size)
                                                     for cam in ds.cameras}
                            frame[STATE_KEY] = s[i]
                            frame["action"] = delta[i] if action == "delta" else nxt[i]
                            if action == "both":
                                frame["action.delta"] = delta[i]
                            frame["task"] = text
                            writer.add_frame(frame)
                        writer.save_episode(parallel_encoding=False)
                        quiet_ffmpeg()
                        frames += n
                        episodes_meta.append({"index": len(episodes_meta), "name": ep.name, "source": ep.source,
                                              "holodex_episode": ep.index, "task": text,
                                              "start_ns": int(stamps_all[rows[0]]),
                                              "tick_index": [int(t) for t in ticks_all[rows]]})
                        bar.advance(1)
            finally:
                writer.finalize()
        images_dir = tmp / "images"  # the frames lerobot staged as PNG before encoding them
        if video and images_dir.is_dir():
            shutil.rmtree(images_dir)
        meta = {"written_by": "holodex export-dataset", "source": str(Path(dataset).resolve()),
                "hz": ds.hz, "fps": rate, "tick_step": step, "skip": k, "action": action,
                "image_size": image_size,
                "action_doc": {"next": "action = s[t+1], the next frame's state",
                               "command": "action = c[t+1], the commanded target at the next frame",
                               "delta": f"action = s[t+{k}] - s[t]",
                               "both": f"action = s[t+1]; action.delta = s[t+{k}] - s[t]"}[action],
                "joint_names": list(ds.joint_names), "cameras": list(ds.cameras),
                "episodes": episodes_meta}
        (tmp / HOLODEX_META).write_text(json.dumps(meta, indent=1))
    return {"dataset": str(out), "format": "lerobot", "codebase_version": _version(out),
            "fps": rate, "episodes": len(episodes_meta), "frames": frames,
            "cameras": list(ds.cameras), "video": video, "action": action, "skip": k}


def _sized(image: Any, size: int | None) -> np.ndarray:
    if size is None:
        return np.asarray(image)
    from holodex_cli.imageops import crop_resize

    return crop_resize(np.array(image)[None], size=int(size))[0]


def _version(out: Path) -> str:
    try:
        return str(json.loads((out / "meta" / "info.json").read_text())["codebase_version"])
    except (OSError, ValueError, KeyError):
        return "?"
