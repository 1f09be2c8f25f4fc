"""Library messages name a setting by its field in backticks; a command shows it as its flag.

The library never spells a command-line flag: ``UsageError("`batch_size` must be >= 1")`` reads
the same to a Python caller (the keyword or config field to change) and, through the command
layer, as ``--batch-size must be >= 1`` on the command line. Each command's table comes from its
own options (parameter name -> first long flag, e.g. ``threads`` -> ``--threads``) and from its
``Saved`` table (the saved config's fields -> options, e.g. ``num_threads`` -> ``--threads``), so
a renamed field is shown as the flag that sets it. A name the command does not have stays as it
is, in backticks (another stage's setting, or one only the library has).

Errors are translated on their way out of the command; log records while it runs (the CLI's log
handler carries ``FlagFilter``); and everything it prints through ``_ui.info`` and
``_ui.result`` (notes and summaries built from library results).
"""

from __future__ import annotations

import functools
import logging
import re
from typing import Any, Callable, Optional

from holodex_cli.errors import HolodexError

try:  # typer >= 0.29 vendors click (as cli.py's exceptions)
    from typer._click.globals import get_current_context
except ImportError:  # older typer on top of click
    from click import get_current_context

FIELD = re.compile(r"`([A-Za-z_][A-Za-z0-9_]*)`")

# the tables of the commands running now (innermost last: ``rerun`` runs another command)
_running: list[dict[str, str]] = []


def long_options(command: Any) -> dict[str, Any]:
    """{first long flag: click parameter} of ``command``'s options (arguments left out)."""
    out: dict[str, Any] = {}
    for p in getattr(command, "params", ()):
        long = [o for o in p.opts if o.startswith("--")]
        if long and getattr(p, "param_type_name", "") != "argument":
            out[long[0]] = p
    return out


def flag_table(command: Any, saved: Any = None) -> dict[str, str]:
    """{parameter or saved-config field name: flag} for one command."""
    table = {p.name: flag for flag, p in long_options(command).items()}
    for field, option in (getattr(saved, "fields", None) or {}).items():
        name = option[0] if isinstance(option, tuple) else option
        table.setdefault(field.rsplit(".", 1)[-1], f"--{name}")
    return table


def to_flags(text: str, table: Optional[dict[str, str]] = None) -> str:
    """``text`` with each backticked name the command has replaced by its flag."""
    if table is None:
        table = _running[-1] if _running else {}
    return FIELD.sub(lambda m: table.get(m.group(1), m.group(0)), text)


def speaks_flags(saved: Any = None) -> Callable[[Callable], Callable]:
    """Decorate a typer command function (below ``@app.command``): its errors name its flags."""
    def decorate(func: Callable) -> Callable:
        @functools.wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            table = flag_table(getattr(get_current_context(silent=True), "command", None), saved)
            _running.append(table)
            try:
                return func(*args, **kwargs)
            except HolodexError as e:
                if e.args and isinstance(e.args[0], str):
                    e.args = (to_flags(e.args[0], table), *e.args[1:])
                raise
            finally:
                _running.pop()

        return wrapper

    return decorate


class FlagFilter(logging.Filter):
    """Shows the running command's flags in log records (warnings from the library)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if _running:
            message = record.getMessage()
            translated = to_flags(message)
            if translated != message:
                record.msg, record.args = translated, None
        return True
