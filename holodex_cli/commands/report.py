"""``holodex report``: sweep results -> tables in the terminal, CSV, plots, report.md/html."""

from __future__ import annotations

from pathlib import Path
from typing import List

import typer

from holodex_cli.commands._config import Saved, configurable


def _sweeps(manifest: dict) -> list[tuple[str, str, None]]:
    return [(f"sweep_{i}", p, None) for i, p in enumerate(manifest.get("sweeps") or [])]


# a report has no options beyond --out: its manifest's (empty) saved config is the sweeps' list
SAVED = Saved(kind="report", command=("report",), section="", fields={},
              ignore=frozenset(), inputs=_sweeps)


def _rich_table(t: dict):
    from rich.table import Table

    table = Table(title=t["title"], caption=t.get("note") or None, title_justify="left")
    for i, col in enumerate(t["columns"]):
        table.add_column(col, justify="left" if i == 0 else "center", no_wrap=i == 0)
    for row in t["rows"]:
        table.add_row(*(cell.replace(" ± ", "±") for cell in row))
    return table


def register(app: typer.Typer) -> None:
    @app.command("report")
    @configurable(SAVED)
    def report(
        sweeps: List[Path] = typer.Argument(..., help="Sweep directory (from ablate); several shards are combined."),
        out: Path = typer.Option(..., "--out", help="Report directory to write."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing report."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Success table with 95% intervals, MSE per algorithm x policy x dataset size, plots, neighbour strips; report.html and report.md."""
        from holodex_cli.commands import _ui
        from holodex_cli.reporting.report import build_report

        summary = build_report(sweeps, out, overwrite=overwrite, progress=_ui.rich_progress)
        if as_json:
            _ui.print_json(summary)
            return
        _ui.result(summary["verdict"])
        if _ui._state["verbosity"] >= 0:  # the tables are the result: stdout (progress: stderr)
            for t in summary["tables"]:
                _ui.out_console.print(_rich_table(t))
        _ui.result(f"report: {summary['html']} (also {summary['markdown']}, tables/*.csv, "
                   f"{len(summary['figures'])} figures)")
