"""Shared terminal plumbing for the typer commands: stderr console, progress bars, --json."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from typing import Any, Iterator

from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                           TimeElapsedColumn, TimeRemainingColumn, TransferSpeedColumn)

from holodex_cli.artifacts import to_jsonable
from holodex_cli.commands._flags import to_flags

import os

# Off a terminal (a log file, a pipe, CI) rich would wrap at 80 columns and cut the report's
# wide tables down to "…"; give it room there unless COLUMNS says otherwise.
PLAIN_WIDTH = 200


def _width(stream) -> int | None:
    tty = getattr(stream, "isatty", lambda: False)()
    return None if tty or os.environ.get("COLUMNS") else PLAIN_WIDTH


err_console = Console(stderr=True, width=_width(sys.stderr))
out_console = Console(width=_width(sys.stdout))

_state = {"verbosity": 0, "debug": False}


class _RichTask:
    def __init__(self, progress: Progress, task_id: int):
        self._progress = progress
        self._id = task_id

    def advance(self, amount: float = 1, **fields: Any) -> None:
        info = "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in fields.items())
        if info:
            self._progress.update(self._id, advance=amount, info=info)
        else:
            self._progress.update(self._id, advance=amount)

    def set_total(self, total: float | None) -> None:
        self._progress.update(self._id, total=total)


PLAIN_EVERY_S = 5.0  # where stderr is not a terminal: a plain progress line this often


def _amount(x: float, unit: str) -> str:
    return f"{x / 1e6:.1f} MB" if unit == "B" else f"{x:.0f}"


class _PlainTask:
    """Progress as plain lines on stderr (nohup, SLURM, CI): one every PLAIN_EVERY_S seconds
    and one at the end, with count, percentage, rate and ETA."""

    def __init__(self, description: str, total: float | None, unit: str):
        self.description, self.total, self.unit = description, total, unit
        self.done, self.info = 0.0, ""
        self.start = self.last = time.monotonic()

    def advance(self, amount: float = 1, **fields: Any) -> None:
        self.done += amount
        if fields:
            self.info = "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                  for k, v in fields.items())
        if time.monotonic() - self.last >= PLAIN_EVERY_S:
            self.line()

    def set_total(self, total: float | None) -> None:
        self.total = total

    def line(self) -> None:
        now = time.monotonic()
        self.last, elapsed = now, now - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        parts = [f"{self.description}: {_amount(self.done, self.unit)}"]
        if self.total:
            parts[0] += f"/{_amount(self.total, self.unit)} ({100 * self.done / self.total:.0f}%)"
        per = "MB/s" if self.unit == "B" else f"{self.unit}/s"
        parts.append(f"{rate / 1e6 if self.unit == 'B' else rate:.1f} {per}")
        parts.append(f"{elapsed:.0f} s elapsed")
        if self.total and rate > 0 and self.done < self.total:
            parts.append(f"eta {(self.total - self.done) / rate:.0f} s")
        err_console.print(", ".join(parts) + (f"  {self.info}" if self.info else ""),
                          markup=False, highlight=False, soft_wrap=True)


@contextlib.contextmanager
def rich_progress(description: str = "", total: float | None = None,
                  unit: str = "it") -> Iterator[Any]:
    """A progress bar on stderr with throughput and ETA (hidden with -q); where stderr is not a
    terminal, plain lines every few seconds instead (a bar would print nothing until the end)."""
    if _state["verbosity"] >= 0 and not err_console.is_terminal:
        plain = _PlainTask(description, total, unit)
        yield plain
        plain.line()
        return
    if unit == "B":
        rate = TransferSpeedColumn()
    else:
        rate = TextColumn("{task.fields[rate]}")
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn()
               if unit != "B" else TextColumn("{task.percentage:>3.0f}%"), rate,
               TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
               TextColumn("{task.fields[info]}")]
    disable = _state["verbosity"] < 0
    with Progress(*columns, console=err_console, disable=disable, transient=False) as progress:
        task_id = progress.add_task(description, total=total, info="", rate="")
        task = _RichTask(progress, task_id)
        if unit != "B":
            # rich's speed estimate, formatted in the task's own unit
            orig_advance = task.advance

            def advance(amount: float = 1, **fields: Any) -> None:
                orig_advance(amount, **fields)
                speed = progress.tasks[task_id].speed
                if speed:
                    progress.update(task_id, rate=f"{speed:.1f} {unit}/s")

            task.advance = advance  # type: ignore[method-assign]
        yield task


@contextlib.contextmanager
def guarded_output(out: Any, inputs: list[Any], *, rank_zero_only: bool = False,
                   extra: dict[Any, str] | None = None) -> Iterator[None]:
    """For a whole command: refuse an ``out`` over its inputs (exit 3), then hold the output
    lock so a second run to the same ``out`` fails fast (exit 4). ``extra``: more paths the
    command writes (path -> how to name it). Non-zero torchrun ranks write nothing: no lock."""
    import os

    from holodex_cli.artifacts import output_lock, refuse_output_over_inputs

    refuse_output_over_inputs(out, inputs)
    for path, name in (extra or {}).items():
        refuse_output_over_inputs(path, inputs, option=name)
    if rank_zero_only and int(os.environ.get("RANK", "0") or 0) != 0:
        yield
        return
    with output_lock(out):
        yield


def print_json(data: Any) -> None:
    """The one JSON document a --json command prints on stdout."""
    sys.stdout.write(json.dumps(to_jsonable(data), indent=2) + "\n")
    sys.stdout.flush()


def info(message: str) -> None:
    """Logs and notes: stderr (hidden with -q). A library setting named in it (`` `field` ``)
    is shown as the running command's flag, as in its errors."""
    if _state["verbosity"] >= 0:
        err_console.print(to_flags(message))


def result(message: str) -> None:
    """A command's result summary: stdout, so ``holodex CMD > r.txt`` keeps it (hidden with -q;
    --json prints the JSON document instead). Not wrapped at the terminal width."""
    if _state["verbosity"] >= 0:
        out_console.print(to_flags(message), soft_wrap=True, highlight=False, markup=False)
