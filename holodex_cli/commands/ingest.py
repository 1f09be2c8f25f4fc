"""``holodex ingest``: recordings -> an aligned dataset (thin wrapper over holodex_cli.io.ingest)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import List, Optional

import typer

from holodex_cli.commands import _ui
from holodex_cli.commands._config import Saved, configurable, pairs, provenance_inputs
from holodex_cli.words import count


def _crops(value: dict, cfg: dict) -> list[str]:
    """{"*": [x, y, w, h], "cam": [...]} -> ["x,y,w,h", "cam=x,y,w,h"]."""
    return [(f"{cam}=" if cam != "*" else "") + ",".join(str(int(v)) for v in box)
            for cam, box in (value or {}).items()]


def _sources(manifest: dict) -> list[tuple[str, str, None]]:
    """The recordings, in the order they were ingested (provenance ``source_0``, ...)."""
    inputs = (manifest.get("provenance") or {}).get("inputs") or {}
    roles = sorted((r for r in inputs if r.startswith("source_")), key=lambda r: int(r[7:]))
    return provenance_inputs(manifest, *((r, None) for r in roles))


# ingest's --camera named a topic where every other command's names a camera: renamed this release
CAMERA_DEPRECATED = ("ingest --camera TOPIC is deprecated and will name a camera, as in the other "
                     "commands, in the next release: use --camera-topic TOPIC[=NAME]")

# the dataset manifest's ``options`` (IngestConfig) -> ingest's options
SAVED = Saved(
    kind="dataset", command=("ingest",), section="options",
    fields={"cameras": ("camera-topic", pairs), "depth": ("depth", pairs), "no_depth": "no-depth",
            "state": "state", "command": "command", "hz": "hz", "state_sync": "state-sync",
            "tolerance": "tolerance", "min_motion": "min-motion", "skip": "skip",
            "crop": ("crop", _crops), "size": "size", "fit": "fit", "time_source": "time-source",
            "salvage": "salvage", "fail_on_nan": "fail-on-nan", "video.files": ("video", pairs),
            "video.offset": "video-offset", "video.tolerance_s": "video-tolerance"},
    # decoding threads: do not change the dataset
    ignore=frozenset({"workers", "video.threads"}),
    fixed={"video.auto": True},  # the sidecar video lookup: always on from the command line
    absent={"fit": "squash"},  # a dataset made before 0.6.0 resized whatever the aspect ratio
    inputs=_sources)


def register(app: typer.Typer) -> None:
    @app.command("ingest")
    @configurable(SAVED)
    def ingest_command(
        sources: List[Path] = typer.Argument(..., help="MCAP files, rosbag2 folders, ROS 1 .bag / ROS 2 .db3 "
                                                        "files, or folders of them; one episode each; or a "
                                                        "LeRobot v3 dataset folder (an episode per episode)."),
        out: Path = typer.Option(..., "--out", "-o", help="Dataset directory to create."),
        camera_topic: List[str] = typer.Option([], "--camera-topic", help="Camera topic, TOPIC[=NAME] (a "
                                               "LeRobot source: an image feature); repeatable. Default: every "
                                               "colour image topic, named by its first path component."),
        camera: List[str] = typer.Option([], "--camera", hidden=True,
                                         help="Deprecated spelling of --camera-topic (it named a topic)."),
        depth: List[str] = typer.Option([], "--depth", help="Depth topic for a camera, TOPIC=CAMERA; repeatable. "
                                        "Default: a 16UC1/32FC1 topic under the camera's first path component."),
        no_depth: bool = typer.Option(False, "--no-depth", help="Store no depth."),
        state: Optional[str] = typer.Option(None, "--state", help="sensor_msgs/JointState topic of the robot state."),
        command: Optional[str] = typer.Option(None, "--command", help="Commanded joint state topic (optional)."),
        hz: float = typer.Option(5.0, "--hz", help="Rate of the dataset's timeline."),
        state_sync: str = typer.Option("linear", "--state-sync", help="State at a tick: linear | nearest."),
        tolerance: Optional[float] = typer.Option(None, "--tolerance", help="Max camera frame age in seconds "
                                                  "(default: 3 frame periods); older ticks are dropped."),
        min_motion: float = typer.Option(0.0, "--min-motion", help="Keep a tick only if the joints moved this "
                                         "much (L2, rad) since the last kept one."),
        skip: int = typer.Option(1, "--skip", help="Frame-skip k stored as the policies' default (a_t = s[t*+k] - s_t)."),
        crop: List[str] = typer.Option([], "--crop", help="x,y,w,h for every camera or CAMERA=x,y,w,h; repeatable."),
        size: Optional[int] = typer.Option(None, "--size", help="Store images at S x S."),
        fit: str = typer.Option("crop", "--fit", help="A frame that is not square at --size: crop "
                                "(the centre square, of --crop if given: no distortion) | squash "
                                "(resized as is, the aspect ratio changes)."),
        time_source: str = typer.Option("auto", "--time-source", help="Message time: auto (header.stamp when "
                                        "sane, else log time) | header | log."),
        salvage: bool = typer.Option(False, "--salvage", help="Keep the readable prefix of truncated files "
                                     "(exit code 5)."),
        fail_on_nan: bool = typer.Option(False, "--fail-on-nan", help="Fail on NaN/inf joint states "
                                         "instead of dropping them."),
        video: List[str] = typer.Option([], "--video", help="A camera's video file, CAMERA=FILE (one "
                                        "recording only); repeatable. Default: <recording>/<topic with dots>.mp4."),
        video_offset: Optional[str] = typer.Option(None, "--video-offset", help="Frame time = this + pts: "
                                                   "seconds on the recording clock, or +S/-S from the "
                                                   "recording's start. Default: the file's base-stamp tag, "
                                                   "else the recording's start."),
        video_tolerance: float = typer.Option(1.0, "--video-tolerance", help="Report a video whose duration "
                                              "differs from the recording's by more seconds."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing dataset."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Turn raw recordings into an aligned, memory-mapped dataset."""
        from holodex_cli.errors import LossyResult
        from holodex_cli.io.ingest import IngestConfig, ingest
        from holodex_cli.io.ingest_options import parse_cameras, parse_crops, parse_depth
        from holodex_cli.io.video_config import VideoConfig, parse_videos

        from holodex_cli.artifacts import check_new_output

        # before scanning the recordings; an `out` inside a folder of them may be one of them
        # (exit 3), which only the scan can tell, so the library checks that one
        if not any(out.resolve().is_relative_to(Path(s).resolve()) for s in sources):
            check_new_output(out, overwrite, folders=sources)
        if camera:
            logging.getLogger(__name__).warning(CAMERA_DEPRECATED)
        cfg = IngestConfig(cameras=parse_cameras([*camera_topic, *camera]), depth=parse_depth(depth),
                           no_depth=no_depth,
                           state=state, command=command, hz=hz, state_sync=state_sync, tolerance=tolerance,
                           min_motion=min_motion, skip=skip, crop=parse_crops(crop), size=size, fit=fit,
                           time_source=time_source, salvage=salvage, fail_on_nan=fail_on_nan,
                           video=VideoConfig(files=parse_videos(video), offset=video_offset,
                                             tolerance_s=video_tolerance))
        if cfg.video.files:
            from holodex_cli.io.sources import resolve_sources
            from holodex_cli.io.video_config import check_single_recording

            check_single_recording(cfg.video, len(resolve_sources(sources)))
        try:
            summary = ingest(sources, out, cfg, overwrite=overwrite, progress=_ui.rich_progress)
        except LossyResult as e:
            _report(e.result, json_out)
            raise
        _report(summary, json_out)


def _report(summary: dict, json_out: bool) -> None:
    if json_out:
        _ui.print_json(summary)
        return
    cams = ", ".join(summary["topics"]["cameras"])
    _ui.result(f"ingested {count(summary['num_episodes'], 'episode')}, "
               f"{count(summary['num_frames'], 'frame')} "
               f"(cameras: {cams}) -> {summary['dataset']}")
    if summary["dropped_ticks"]:
        _ui.result("dropped ticks: " + ", ".join(f"{k}: {v}" for k, v in summary["dropped_ticks"].items()))
    for s in summary["skipped_episodes"]:
        _ui.info(f"[yellow]skipped[/] {s['source']}: {s['reason']}")
