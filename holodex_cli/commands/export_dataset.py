"""``holodex export-dataset``: a dataset -> another tool's dataset format (thin wrapper over
holodex_cli.io.lerobot_export)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from holodex_cli.commands._config import configurable

FORMATS = ("lerobot",)


def register(app: typer.Typer) -> None:
    @app.command("export-dataset")
    @configurable()
    def export_dataset(
        dataset: Path = typer.Argument(..., help="Dataset directory (from ingest)."),
        fmt: str = typer.Option(..., "--format", help="Output format: lerobot (a LeRobot v3 dataset; "
                                "needs the lerobot extra)."),
        out: Path = typer.Option(..., "--out", "-o", help="Directory to create."),
        fps: Optional[int] = typer.Option(None, "--fps", help="Frame rate written (default: the dataset's "
                                          "--hz; a divisor of it keeps every n-th tick)."),
        video: bool = typer.Option(True, "--video/--images", help="Frames as MP4 video (lossy) or as "
                                   "PNG images in the parquet (lossless)."),
        action: str = typer.Option("auto", "--action", help=r"auto: command where the dataset has "
                                   r"commanded targets, else next; next: action = s\[t+1], the next frame's "
                                   r"state; command: c\[t+1], the commanded target at the next frame (a dataset with a command topic); "
                                   r"delta: s\[t+k] - s_t; both: action = next, action.delta = delta."),
        skip: Optional[int] = typer.Option(None, "--skip", help="k of the delta action (default: the "
                                           "dataset's frame-skip)."),
        task: Optional[str] = typer.Option(None, "--task", help="Task string of every episode (default: "
                                           "the one it came with from LeRobot, else the dataset's name)."),
        vcodec: str = typer.Option("h264", "--vcodec", help="Video codec for --video (h264, hevc, libsvtav1)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Write a dataset in another tool's format (LeRobot v3), through that tool's own writer."""
        from holodex_cli.commands import _ui
        from holodex_cli.errors import UsageError

        if fmt not in FORMATS:
            raise UsageError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        from holodex_cli.artifacts import check_new_output
        from holodex_cli.io.lerobot_export import export_lerobot
        from holodex_cli.words import count

        check_new_output(out, overwrite, [dataset])  # before reading the dataset or lerobot
        summary = export_lerobot(dataset, out, fps=fps, video=video, action=action, skip=skip, task=task,
                                 vcodec=vcodec, overwrite=overwrite, progress=_ui.rich_progress)
        if json_out:
            _ui.print_json(summary)
            return
        _ui.result(f"wrote {summary['dataset']}: LeRobot {summary['codebase_version']} dataset, "
                   f"{count(summary['episodes'], 'episode')}, {count(summary['frames'], 'frame')} "
                   f"at {summary['fps']} fps "
                   f"(cameras: {', '.join(summary['cameras'])}; {'video' if video else 'images'}; "
                   f"action: {summary['action']})")
