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
from holodex_cli.progress import rate_text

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

    def set_eta(self, seconds: float | None) -> None:
        self._progress.update(self._id, eta=seconds)


class _EtaColumn(TimeRemainingColumn):
    """The caller's ETA where it gave one (``set_eta``), else rich's own estimate."""

    def render(self, task: Any) -> Any:
        eta = task.fields.get("eta")
        if eta is None or task.finished:
            return super().render(task)
        from rich.text import Text

        minutes, seconds = divmod(int(round(eta)), 60)
        hours, minutes = divmod(minutes, 60)
        return Text(f"{hours:d}:{minutes:02d}:{seconds:02d}", style="progress.remaining")


PLAIN_EVERY_S = 5.0  # where stderr is not a terminal: a plain progress line this often


def _amount(x: float, unit: str) -> str:
    return f"{x / 1e6:.1f} MB" if unit == "B" else f"{x:.0f}"


class _PlainTask:
    """Progress as plain lines on stderr (nohup, SLURM, CI): one every PLAIN_EVERY_S seconds
    and one at the end, with count, percentage, rate and ETA."""

    def __init__(self, description: str, total: float | None, unit: str):
        self.description, self.total, self.unit = description, total, unit
        self.done, self.info, self.eta = 0.0, "", None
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

    def set_eta(self, seconds: float | None) -> None:
        self.eta = seconds

    def line(self) -> None:
        now = time.monotonic()
        self.last, elapsed = now, now - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        parts = [f"{self.description}: {_amount(self.done, self.unit)}"]
        if self.total:
            parts[0] += f"/{_amount(self.total, self.unit)} ({100 * self.done / self.total:.0f}%)"
        if self.unit == "B":
            parts.append(f"{rate / 1e6:.1f} MB/s")
        elif rate > 0:
            parts.append(rate_text(rate, self.unit))
        parts.append(f"{elapsed:.0f} s elapsed")
        if self.total and self.done < self.total:
            eta = self.eta if self.eta is not None else (
                (self.total - self.done) / rate if rate > 0 else None)
            if eta is not None:
                parts.append(f"eta {eta:.0f} s")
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
               TimeElapsedColumn(), TextColumn("eta"), _EtaColumn(),
               TextColumn("{task.fields[info]}")]
    disable = _state["verbosity"] < 0
    with Progress(*columns, console=err_console, disable=disable, transient=False) as progress:
        task_id = progress.add_task(description, total=total, info="", rate="", eta=None)
        task = _RichTask(progress, task_id)
        if unit != "B":
            # rich's speed estimate, formatted in the task's own unit
            orig_advance = task.advance

            def advance(amount: float = 1, **fields: Any) -> None:
                orig_advance(amount, **fields)
                t = progress.tasks[task_id]
                # rich's windowed speed; over the whole run where units are slower than its
                # window (a sweep's cells), where it has none
                speed = t.speed or (t.completed / t.elapsed if t.elapsed else None)
                if speed:
                    progress.update(task_id, rate=rate_text(speed, unit))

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
    """A command's result summary: stdout, so ``holodex CMD > r.txt`` keeps it (shown with -q
    too: quiet hides progress and notes, not what the command found; --json prints the JSON
    document instead). Not wrapped at the terminal width. Muted (``_state["mute_results"]``)
    where a command runs another as its stage and prints its own document (``rerun --json``)."""
    if _state.get("mute_results"):
        return
    out_console.print(to_flags(message), soft_wrap=True, highlight=False, markup=False)
