"""``holodex inspect``: what a recording or a dataset holds (thin wrapper over holodex_cli.io.inspect)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from holodex_cli.commands import _ui
from holodex_cli.commands._flags import speaks_flags


def register(app: typer.Typer) -> None:
    @app.command("inspect")
    @speaks_flags()
    def inspect_command(
        path: Path = typer.Argument(..., help="A recording (.mcap, rosbag2 folder, .bag, .db3), a folder "
                                              "of them, or a holodex dataset."),
        json_out: bool = typer.Option(False, "--json", help="Print one JSON document."),
    ) -> None:
        """Show topics, rates and images of a recording, or the contents of a dataset."""
        from holodex_cli.io.inspect import inspect_path

        report = inspect_path(path, progress=_ui.rich_progress)
        if json_out:
            _ui.print_json(report)
        elif report["kind"] == "recordings":
            for r in report["recordings"]:
                _print_recording(r)
        elif report["kind"] == "recording":
            _print_recording(report)
        elif report["kind"] == "dataset":
            _print_dataset(report)
        else:
            _print_artefact(report)


def _print_artefact(r: dict[str, Any]) -> None:
    con = _ui.out_console
    what = r.get("description") or "an artefact"
    con.print(f"[bold]{r['path']}[/]  {what}: kind {r['kind']!r}, format version "
              f"{r['format_version']}", highlight=False)
    if r.get("note"):
        con.print(f"[yellow]{r['note']}[/]", highlight=False)
    prov = r.get("provenance") or {}
    for key in ("command", "created"):
        if prov.get(key):
            con.print(f"  {key}: {prov[key]}", highlight=False)


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return str(n)


def _print_recording(r: dict[str, Any]) -> None:
    from rich.table import Table

    con = _ui.out_console
    con.print(f"[bold]{r['path']}[/]  {r['format']}, {_size(r['size_bytes'])}, {r['message_count']} messages, "
              f"{r['duration_s']} s", highlight=False)
    if r["truncated"]:
        con.print(f"[yellow]{r['truncated']}[/]", highlight=False)
    table = Table(box=None, pad_edge=False)
    for col in ("topic", "type", "enc", "count", "rate Hz", "span s", "image / joints"):
        numeric = col in ("count", "rate Hz", "span s")
        table.add_column(col, justify="right" if numeric else "left", no_wrap=True)
    for t in r["topics"]:
        extra = ""
        if "image" in t:
            im = t["image"]
            extra = f"{im.get('width', '?')}x{im.get('height', '?')} {im['encoding']}"
        elif "joints" in t:
            extra = f"{len(t['joints'])} joints"
        if "undecodable" in t:
            extra = "[red]undecodable[/]"
        table.add_row(t["topic"], t["type"], t["encoding"], str(t["count"]), str(t.get("rate_hz", "")),
                      str(t.get("span_s", "")), extra)
    _print_unwrapped(table)
    for topic, reason in r["undecodable"].items():
        con.print(f"[red]undecodable[/] {topic}: {reason}", highlight=False)
    from holodex_cli.io.video_config import METADATA_RECORD

    metadata = [k for k in r["metadata"] if k != METADATA_RECORD]  # that one: "video ..." below
    if metadata:
        con.print("metadata: " + ", ".join(metadata), highlight=False)
    _print_video(r.get("video") or {})


def _print_unwrapped(table: Any) -> None:
    """A table whose cells are names to copy (topics, message types): each row on one line,
    as wide as it needs, never a name cut mid-word to fit the terminal's columns."""
    from rich.console import Console
    from rich.measure import Measurement

    con = _ui.out_console
    need = Measurement.get(con, con.options.update_width(100_000), table).maximum
    if need > con.width:  # (print's own width= is capped at the console's)
        con = Console(file=con.file, width=need, force_terminal=con.is_terminal,
                      color_system=con.color_system, no_color=con.no_color)
    con.print(table)


def _print_video(video: dict[str, Any], indent: str = "") -> None:
    con = _ui.out_console
    for topic, v in video.items():
        if v.get("source") == "file":
            line = (f"{indent}video {topic}: {v.get('file')} ({v.get('codec')}, {v.get('frames')} frames, "
                    f"{v.get('duration_s')} s), frame time = pts + offset from {v.get('offset_rule')}")
        else:
            line = f"{indent}video {topic}: {v.get('codec', '?')} CompressedVideo, frame time = message timestamp"
        con.print(line, highlight=False)
        for key in ("duration_mismatch", "truncated"):
            if v.get(key):
                con.print(f"{indent}  [yellow]{key.replace('_', ' ')}[/]: {v[key]}", highlight=False)


def _print_dataset(d: dict[str, Any]) -> None:
    con = _ui.out_console
    con.print(f"[bold]{d['path']}[/]  dataset v{d['format_version']}, {_size(d['size_on_disk'])}", highlight=False)
    con.print(f"episodes {d['episodes']}, frames {d['frames']}, {d['hz']} Hz, k = {d['k']}, "
              f"commands: {'yes' if d['has_commands'] else 'no'}", highlight=False)
    for c in d["cameras"]:
        con.print(f"camera {c['name']}: {c['width']}x{c['height']} RGB from {c['topic']} "
                  f"({c['encoding']}, source {c['source_size'][1]}x{c['source_size'][0]}"
                  f"{', crop ' + str(tuple(c['crop'])) if c['crop'] else ''})"
                  f"{', depth from ' + c['depth_topic'] if c['depth'] else ''}", highlight=False)
    con.print(f"state: {d['state_dim']} joints: {', '.join(d['joint_names'])}", highlight=False)
    for e in d["episode_list"]:
        if e.get("video"):
            con.print(f"episode {e['name']}:", highlight=False)
            _print_video(e["video"], indent="  ")
    prov = d.get("provenance") or {}
    if prov:
        con.print(f"made by: {prov.get('command', '?')} at {prov.get('created', '?')}", highlight=False)
