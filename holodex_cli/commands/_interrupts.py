"""What an interrupted command says it kept, and the command line that continues it.

A command that keeps something on purpose when SIGINT/SIGTERM stops it (train-encoder's
checkpoints, the quickstart's finished stages) wraps its work in ``errors.on_interrupt``; the
CLI's one line then reads "interrupted (SIGINT); kept ...; continue with: holodex ...". Every
other command's outputs are atomic, and its line says that no partial output was kept.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Iterable


def continue_command(add: str, drop: Iterable[str] = ()) -> str:
    """This run's command line (as typed, global options included) with flag ``add`` appended
    where it is missing and the flags in ``drop`` left out: what to type to continue."""
    from holodex_cli.commands import _ui

    argv = list(_ui._state.get("argv") or sys.argv[1:])
    dropped = set(drop)
    argv = [a for a in argv if a not in dropped]
    if add not in argv:
        argv.append(add)
    return shlex.join(["holodex", *argv])


def size_text(paths: Iterable[Path]) -> str:
    """Bytes of the files under ``paths`` (files or directories), e.g. "160 MB"."""
    total = 0
    for p in paths:
        files = [p] if p.is_file() else (q for q in p.rglob("*") if q.is_file())
        for f in files:
            try:
                total += f.stat().st_size
            except OSError:  # removed meanwhile
                pass
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if total >= scale:
            return f"{total / scale:.0f} {unit}" if total >= 10 * scale else f"{total / scale:.1f} {unit}"
    return f"{total} bytes"
