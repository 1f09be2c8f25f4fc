"""The object's privileged pose: recorded beside each demo, compared in the retrieval diagnostic.

A policy never sees it. The recorder samples it at ``TRACK_HZ`` into each recording's metadata
(``object_track``), so that a dataset row knows where the object was in that demo frame, and the
scoring loop compares it with the live episode's pose to say how good a retrieval was.

A task may define ``object_pose(world) -> dict[str, float]`` (its object's current pose) and
``pose_error(a, b, obj_a, obj_b) -> dict[str, float]`` (named errors, with a ``"cost"`` entry
that ranks them; ``b`` may hold one array per key and ``obj_b`` a list, one per demo frame). Without them the pose is the episode's sampled start pose (a fixed target),
and the error is the distance of the shared x/y/z entries in mm.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

import numpy as np

TRACK_HZ = 10.0
TRACK_KEY = "object_track"


def current_pose(task, world, setup) -> dict[str, float]:
    fn = getattr(task, "object_pose", None)
    if fn is not None:
        return {k: float(v) for k, v in fn(world).items()}
    return {k: float(v) for k, v in setup.object_pose.items() if isinstance(v, (int, float))}


def pose_error(task, a: Mapping[str, float], b: Mapping[str, float], obj_a=None, obj_b=None
               ) -> dict[str, float]:
    fn = getattr(task, "pose_error", None)
    if fn is not None:
        return fn(a, b, obj_a, obj_b)
    keys = [k for k in ("x", "y", "z") if k in a and k in b]
    mm = 1000.0 * np.sqrt(sum(np.square(np.subtract(a[k], b[k])) for k in keys))
    return {"position_mm": mm, "cost": mm}


def encode_track(times: list[float], poses: list[dict[str, float]]) -> str:
    names = sorted(poses[0]) if poses else []
    return json.dumps({"hz": TRACK_HZ, "names": names, "t": [round(t, 4) for t in times],
                       "values": [[round(p[n], 6) for n in names] for p in poses]})


def recorded_tasks(dataset) -> set[str]:
    """The sim tasks a dataset's episodes were recorded on (metadata ``holodex.sim.task``)."""
    tasks = {((ep.metadata or {}).get("holodex.sim") or {}).get("task") for ep in dataset.episodes}
    tasks.discard(None)
    return tasks


def dataset_poses(dataset) -> list[dict[str, float] | None]:
    """The privileged pose of every dataset row (the episode's track linearly interpolated at
    the row's time), or None where its recording has no track."""
    poses: list[dict[str, float] | None] = [None] * dataset.num_frames
    stamps = np.asarray(dataset.timestamps)
    for ep in dataset.episodes:
        meta = (ep.metadata or {}).get("holodex.sim") or {}
        if TRACK_KEY not in meta or "stamp_origin_ns" not in meta:
            continue
        track = json.loads(meta[TRACK_KEY])
        times = np.asarray(track["t"], float)
        values = np.asarray(track["values"], float).reshape(len(times), len(track["names"]))
        at = (stamps[ep.start:ep.stop].astype(np.int64) - int(meta["stamp_origin_ns"])) / 1e9
        cols = [np.interp(at, times, values[:, j]) for j in range(values.shape[1])]
        for i, row in enumerate(range(ep.start, ep.stop)):
            poses[row] = {n: float(c[i]) for n, c in zip(track["names"], cols)}
    return poses


def dataset_objects(dataset) -> list[Any]:
    """The ObjectSpec of every dataset row's recording (None where unknown)."""
    from holodex_cli.sim.objects import ObjectSpec

    out: list[Any] = [None] * dataset.num_frames
    for ep in dataset.episodes:
        meta = (ep.metadata or {}).get("holodex.sim") or {}
        if "object" in meta:
            obj = ObjectSpec.from_json(meta["object"])
            out[ep.start:ep.stop] = [obj] * (ep.stop - ep.start)
    return out
