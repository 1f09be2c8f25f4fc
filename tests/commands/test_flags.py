"""Library messages name fields in backticks; each command shows them as its own flags."""

import ast
import logging
import re
from pathlib import Path

import pytest
import typer

import holodex_cli
from holodex_cli.cli import app
from holodex_cli.commands import _flags
from holodex_cli.commands._config import SAVED
from holodex_cli.commands._flags import FlagFilter, flag_table, to_flags
from holodex_cli.errors import UsageError
from holodex_cli.sim.recorder import RecordConfig
from tests.commands.cli import run


def _command(*names):
    command = typer.main.get_command(app)
    for name in names:
        command = command.commands[name]
    return command


def test_known_names_become_flags_and_others_stay_as_they_are():
    table = {"batch_size": "--batch-size", "num_threads": "--threads"}
    assert to_flags("`batch_size` must be >= 1; `num_threads` 2; `ivf_nlist` 9; a `b", table) == \
        "--batch-size must be >= 1; --threads 2; `ivf_nlist` 9; a `b"
    assert to_flags("no names here", table) == "no names here"


def test_a_commands_table_holds_its_options_and_its_saved_fields_renamed():
    table = flag_table(_command("train-encoder"), SAVED["encoder"])
    assert table["batch_size"] == "--batch-size"
    assert table["as_json"] == "--json"
    assert table["num_threads"] == "--threads"  # the saved config's field for --threads
    assert "dataset" not in table  # an argument, not an option
    sim = flag_table(_command("sim", "record"), SAVED["sim-recording"])
    assert sim["size"] == "--size" and sim["image_size"] == "--size"


def test_the_library_names_the_field_and_the_command_line_the_flag(capsys, tmp_path):
    with pytest.raises(UsageError, match=r"^`image_size` must be within 16\.\.512, got 8$"):
        RecordConfig(task="spin", episodes=1, image_size=8).validate()
    code, _, err = run(capsys, "sim", "record", "--task", "spin", "--episodes", "1", "--size", "8",
                       "--out", tmp_path / "rec")
    assert code == 3
    assert "--size must be within 16..512, got 8" in err and "`" not in err  # the field image_size
    assert not (tmp_path / "rec").exists()


def test_warnings_while_a_command_runs_name_its_flags():
    record = logging.LogRecord("holodex_cli.io.scan", logging.WARNING, __file__, 1,
                               "%s: kept as `time_source` header asks", ("a.mcap",), None)
    _flags._running.append({"time_source": "--time-source"})
    try:
        assert FlagFilter().filter(record)
    finally:
        _flags._running.pop()
    assert record.getMessage() == "a.mcap: kept as --time-source header asks"
    outside = logging.LogRecord("x", logging.WARNING, __file__, 1, "`time_source`", None, None)
    FlagFilter().filter(outside)  # no command running: left alone
    assert outside.getMessage() == "`time_source`"


# -- the library never spells a flag ------------------------------------------------------------

FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
# flags of other tools that a message may quote
FOREIGN = {"--storage-preset-profile"}
PACKAGE = Path(holodex_cli.__file__).parent
COMMAND_LAYER = {PACKAGE / "cli.py", PACKAGE / "entry.py"}


def _message_strings(tree: ast.AST):
    """String constants in code (not docstrings): what errors, warnings and defaults say."""
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = getattr(node, "body", [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            yield node


def _spelled_flags(path: Path, root: Path = PACKAGE.parent) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return [f"{path.relative_to(root)}:{node.lineno}: {flag}"
            for node in _message_strings(tree) for flag in FLAG.findall(node.value)
            if flag not in FOREIGN]


def test_no_library_module_spells_a_flag():
    library = [p for p in PACKAGE.rglob("*.py")
               if "commands" not in p.relative_to(PACKAGE).parts and p not in COMMAND_LAYER]
    assert len(library) > 50
    found = [hit for p in sorted(library) for hit in _spelled_flags(p)]
    assert found == []


def test_the_checker_finds_a_flag_in_a_message_and_not_in_a_docstring(tmp_path):
    module = tmp_path / "probe.py"
    module.write_text('"""Docs may say --out."""\n\n\ndef f():\n    """--resume too."""\n'
                      '    raise ValueError(f"pass --overwrite, not `overwrite` {1}")  # or --x\n')
    assert _spelled_flags(module, tmp_path) == ["probe.py:6: --overwrite"]
