"""``holodex inspect``: what is in a recording or a dataset, as a JSON-able dict."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.artefact_kinds import KINDS
from holodex_cli.artifacts import MANIFEST
from holodex_cli.manifests import load_manifest
from holodex_cli.io.messages import IMAGE_KINDS, JOINT_STATE, to_image, to_joints
from holodex_cli.io.recording import Recording, UndecodableTopic
from holodex_cli.io.sources import resolve_sources
from holodex_cli.progress import ProgressFactory, null_progress


def inspect_path(path: str | Path, progress: ProgressFactory = null_progress) -> dict[str, Any]:
    """A dataset (a directory with a manifest), a recording, or a folder of recordings."""
    path = Path(path)
    if path.is_dir() and (path / MANIFEST).is_file():
        return inspect_artifact(path)
    sources = resolve_sources([path])
    reports = []
    for src in sources:
        with src.open(salvage=True) as rec:
            reports.append(inspect_recording(rec, progress))
    if len(reports) == 1 and sources[0].path == path:
        return reports[0]
    return {"kind": "recordings", "path": str(path), "recordings": reports}


def _first_message_info(rec: Recording, topic: str, kind: str | None, raw: Any) -> dict[str, Any]:
    """Image size/encoding or joint names from a topic's first message."""
    msg = rec.decode(raw)
    if kind in IMAGE_KINDS:
        from holodex_cli.io.images import decode_image, image_encoding  # OpenCV: the train extra

        im = to_image(kind, msg)
        info: dict[str, Any] = {"encoding": image_encoding(im)}
        try:
            px = decode_image(im)
            info.update(height=int(px.shape[0]), width=int(px.shape[1]))
        except ValueError as e:
            info["error"] = str(e)
        return {"image": info}
    if kind == JOINT_STATE:
        j = to_joints(msg)
        return {"joints": j.names or [f"j{i}" for i in range(j.position.size)]}
    return {}


def inspect_recording(rec: Recording, progress: ProgressFactory = null_progress) -> dict[str, Any]:
    topics = rec.topics()
    undecodable = rec.undecodable(probe=False)
    times: dict[str, list[int]] = {t: [] for t in topics}
    firsts: dict[str, Any] = {}
    with progress(f"reading {rec.path.name}", total=max(rec.size_bytes, 1), unit="B") as task:
        done = 0
        for i, m in enumerate(rec.messages(list(topics))):
            times[m.topic].append(m.log_time)
            firsts.setdefault(m.topic, m)
            if i % 512 == 0:
                task.advance(rec.stats.bytes_read - done)
                done = rec.stats.bytes_read
        task.advance(max(rec.size_bytes - done, 0))
    rows = []
    for name, info in topics.items():
        t = np.sort(np.array(times[name], np.int64))
        row: dict[str, Any] = {"topic": name, "type": info.type, "encoding": info.encoding,
                               "count": int(len(t)) if rec.truncation else info.count}
        if len(t):
            row.update(start_ns=int(t[0]), end_ns=int(t[-1]), span_s=round((t[-1] - t[0]) / 1e9, 3))
        if len(t) >= 2 and np.median(np.diff(t)) > 0:
            row["rate_hz"] = round(1e9 / float(np.median(np.diff(t))), 3)
        if name in firsts and name not in undecodable:
            try:
                row.update(_first_message_info(rec, name, info.kind, firsts[name]))
            except UndecodableTopic as e:
                undecodable[name] = str(e)
        if name in undecodable:
            row["undecodable"] = undecodable[name]
        rows.append(row)
    all_t = [r for r in rows if "start_ns" in r]
    start = min((r["start_ns"] for r in all_t), default=None)
    end = max((r["end_ns"] for r in all_t), default=None)
    return {
        "kind": "recording", "path": str(rec.path), "format": rec.format, "size_bytes": rec.size_bytes,
        "indexed": getattr(rec, "indexed", None),
        "truncated": rec.truncation.describe() if rec.truncation else None,
        "message_count": sum(len(v) for v in times.values()),
        "start_ns": start, "end_ns": end,
        "duration_s": round((end - start) / 1e9, 3) if start is not None else None,
        "topics": rows, "undecodable": undecodable, "metadata": rec.metadata(),
        "video": video_report(rec.metadata()),
    }


def video_report(metadata: dict[str, Any]) -> dict[str, Any]:
    """topic -> how its video frames were read and timed (offset rule, checks), from the
    ``holodex.video`` metadata record that ingest keeps with each episode."""
    from holodex_cli.io.video_config import METADATA_RECORD

    out: dict[str, Any] = {}
    for topic, text in (metadata.get(METADATA_RECORD) or {}).items():
        try:
            out[topic] = json.loads(text) if isinstance(text, str) else text
        except ValueError:
            out[topic] = {"report": text}
    return out


def describe_artifact(path: Path, manifest: dict[str, Any]) -> dict[str, Any]:
    """What an artefact other than a dataset is, from its manifest alone (nothing is loaded)."""
    kind = KINDS.get(manifest.get("kind")) if isinstance(manifest.get("kind"), str) else None
    version = manifest.get("format_version")
    out: dict[str, Any] = {"kind": manifest.get("kind"), "path": str(path), "format_version": version}
    if kind is None:
        out["note"] = f"not a kind this release knows (it knows {', '.join(KINDS)})"
    else:
        out["description"] = kind.description
        out["readable"] = version in kind.readable
        if not out["readable"]:
            out["note"] = (f"format version {version}; this release reads "
                           f"{', '.join(map(str, kind.readable))}: {kind.fix}")
    out["provenance"] = manifest.get("provenance")
    return out


def inspect_artifact(path: Path) -> dict[str, Any]:
    manifest = load_manifest(path)
    if manifest.get("kind") != "dataset":
        return describe_artifact(path, manifest)
    from holodex_cli.io.dataset import Dataset

    ds = Dataset.open(path)
    cams = [{"name": c.name, "topic": c.topic, "height": c.height, "width": c.width,
             "source_size": [c.source_height, c.source_width], "crop": c.crop, "depth": c.depth_topic is not None,
             "depth_topic": c.depth_topic, "encoding": c.encoding, "channel_order": c.channel_order}
            for c in ds.camera_specs.values()]
    m = ds.manifest
    return {
        "kind": "dataset", "path": str(path), "format_version": m["format_version"],
        "episodes": len(ds.episodes), "frames": ds.num_frames, "cameras": cams,
        "image_size": [cams[0]["height"], cams[0]["width"]] if cams else None,
        "state_dim": ds.state_dim, "joint_names": ds.joint_names, "k": ds.skip, "hz": ds.hz,
        "has_commands": ds.commands is not None, "size_on_disk": ds.size_on_disk(),
        "episode_list": [{"index": e.index, "name": e.name, "frames": e.length, "source": e.source,
                          **({"video": video_report(e.metadata)} if video_report(e.metadata) else {})}
                         for e in ds.episodes],
        "dropped_ticks": m.get("dropped_ticks"), "skipped_episodes": m.get("skipped_episodes"),
        "provenance": m.get("provenance"),
    }
