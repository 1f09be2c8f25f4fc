"""``--config FILE`` for the pipeline commands: option values from a file; flags win.

FILE is one of
  * a TOML file of option names without the leading dashes (``image-size = 64``; ``image_size``
    is read the same), one value per option, of the option's type (a list for a repeatable
    option);
  * a JSON object of the same keys;
  * an artefact directory (or its ``manifest.json``): the resolved config that the artefact
    saved, read through the command's table of saved field -> option (``Saved``).
Every option a command has may come from the file; positional arguments (the inputs) may not.
A value from the file is click's ``default_map``: it is used only where the option was not
given on the command line (its parameter source is then DEFAULT_MAP instead of DEFAULT).

Unreadable files and invalid TOML/JSON are bad input (exit 2); an unknown key or a value of the
wrong type is a bad option (exit 3); either error is one line naming the file and the key.
"""

import dataclasses
import difflib
import functools
import inspect
import json
import math
import sys
import typing
from pathlib import Path
from typing import Any, Callable, Optional, Union

import typer

from holodex_cli.commands._flags import long_options, speaks_flags
from holodex_cli.errors import InputError, UsageError
from holodex_cli.manifests import MANIFEST

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - python 3.10 (pyproject: tomli; python_version < '3.11')
    import tomli as tomllib

# (value, the whole saved section) -> the option's value, or None to leave the option unset
Convert = Callable[[Any, dict], Any]


@dataclasses.dataclass(frozen=True)
class Saved:
    """How one command reads back the resolved config an artefact of ``kind`` saved: the one
    table of saved field -> option for that command, and what ``holodex rerun`` needs.

    ``fields``: saved field (dotted for a nested one, e.g. ``video.files``) -> option name, or
    (option name, convert) where the saved value needs converting (a list to ``0,1,2``, a
    dict to ``KEY=VALUE`` pairs). ``ignore``: saved fields that no option sets and that do not
    change the result (the inputs, which are arguments; the output; fields resolved from
    others). ``fixed``: library-only settings with the value the command always uses; a saved
    config with another value cannot be remade from the command line (an error), unless
    ``superseded`` lists it: a value an older release's command always used for that setting,
    read as today's (the rule that replaced it, e.g. IVF's probe count). Any other
    saved field is an error too, so a field added to a config without a table entry is caught.
    ``absent``: option -> value for a saved config that lacks the field (made before the option
    existed): the behaviour the older release had, where today's default differs.
    ``inputs``: manifest -> [(role, path, option)] of the inputs the artefact was made from
    (option None: a positional argument, in order), for ``holodex rerun``.
    """

    kind: str
    command: tuple[str, ...]  # e.g. ("train-encoder",) or ("sim", "record")
    section: str  # dotted path of the resolved config in the manifest
    fields: dict[str, Union[str, tuple[str, Convert]]]
    ignore: frozenset = frozenset()
    fixed: dict[str, Any] = dataclasses.field(default_factory=dict)
    superseded: dict[str, tuple] = dataclasses.field(default_factory=dict)
    absent: dict[str, Any] = dataclasses.field(default_factory=dict)
    inputs: Callable[[dict], list[tuple[str, str, Optional[str]]]] = lambda m: []
    # extra options for a rerun (e.g. no checkpoints beside --out), or manifest -> those options
    rerun_options: Union[tuple[str, ...], Callable[[dict], tuple[str, ...]]] = ()
    inputs_required: bool = True  # False: the stage has no inputs (sim record)
    # does a rerun reproduce the content hash (measured, see README), or manifest -> whether
    deterministic: Union[bool, Callable[[dict], bool]] = True


# kind -> Saved, filled in as the commands are registered; read by ``holodex rerun``
SAVED: dict[str, Saved] = {}


# -- conversions for the tables -----------------------------------------------------------------

def index_list(value: Any, section: dict) -> Optional[str]:
    """[0, 1, 5] -> "0,1,5"; [] -> "none"."""
    if value is None:
        return None
    return ",".join(str(int(v)) for v in value) if value else "none"


def joined(value: Any, section: dict) -> Optional[str]:
    """["byol", "simclr"] -> "byol,simclr"."""
    return None if value is None else ",".join(str(v) for v in value)


def pairs(value: Any, section: dict) -> list[str]:
    """{"a": 1, "b": None} -> ["a=1", "b"]."""
    return [f"{k}={v}" if v is not None else str(k) for k, v in (value or {}).items()]


def negated(value: Any, section: dict) -> Optional[bool]:
    return None if value is None else not value


def whole(value: Any, section: dict) -> Any:
    """3.0 -> 3 (a float field read by an integer option)."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


# -- the decorator -------------------------------------------------------------------------------

def configurable(saved: Optional[Saved] = None) -> Callable[[Callable], Callable]:
    """Give a typer command function a ``--config FILE`` option (see the module docstring).

    Apply it below ``@app.command(...)``. ``saved``: how the command reads the config its
    artefact saved (None: the command writes no artefact with a config).
    """
    if saved is not None:
        SAVED[saved.kind] = saved

    def decorate(func: Callable) -> Callable:
        hints = typing.get_type_hints(func)
        signature = inspect.signature(func)
        func = speaks_flags(saved)(func)  # library messages name this command's flags

        def load(ctx: typer.Context, value: Optional[Path]) -> Optional[Path]:
            if value is None or ctx.resilient_parsing:
                return value
            values = read_config(value, ctx.command, hints, saved, _name(ctx))
            ctx.default_map = {**(ctx.default_map or {}), **values}
            return value

        @functools.wraps(func)
        def wrapper(*args: Any, config: Optional[Path] = None, **kwargs: Any) -> Any:
            return func(*args, **kwargs)

        option = typer.Option(None, "--config", is_eager=True, callback=load, metavar="FILE",
                              help="Options from a TOML file (image-size = 64; flags given here "
                                   "win), a JSON file, or an artefact whose saved config to reuse.")
        params = [p.replace(annotation=hints.get(p.name, p.annotation))
                  for p in signature.parameters.values()]
        params.append(inspect.Parameter("config", inspect.Parameter.KEYWORD_ONLY, default=option,
                                        annotation=Optional[Path]))
        wrapper.__signature__ = signature.replace(parameters=params)  # type: ignore[attr-defined]
        wrapper.__annotations__ = {**hints, "config": Optional[Path]}
        return wrapper

    return decorate


def _name(ctx: typer.Context) -> str:
    """"holodex sim record" (whatever the program was called)."""
    names = []
    while ctx.parent is not None:
        names.append(ctx.info_name or "")
        ctx = ctx.parent
    return " ".join(["holodex", *reversed(names)])


def provenance_inputs(manifest: dict, *roles: tuple[str, Optional[str]]) -> list[tuple[str, str, Optional[str]]]:
    """(role, path, option) of the named provenance inputs that the manifest records."""
    inputs = (manifest.get("provenance") or {}).get("inputs") or {}
    return [(role, inputs[role]["path"], option) for role, option in roles
            if isinstance(inputs.get(role), dict) and "path" in inputs[role]]


# -- reading --------------------------------------------------------------------------------------

def read_config(path: Path, command: Any, hints: dict[str, Any], saved: Optional[Saved],
                name: str) -> dict[str, Any]:
    """{parameter name: value} from ``path``, checked against ``command``'s options."""
    raw = _read(Path(path), saved, name)
    options = {flag[2:]: p for flag, p in long_options(command).items() if p.name != "config"}
    arguments = {p.name for p in command.params} - {p.name for p in options.values()} - {"config"}
    values: dict[str, Any] = {}
    for key, value in raw.items():
        flag = str(key).strip().replace("_", "-")
        p = options.get(flag)
        if p is None:
            if flag == "config":
                raise UsageError(f"key {key!r}: a config file cannot name another one", path=path)
            if flag.replace("-", "_") in arguments:
                raise UsageError(f"key {key!r} is an argument of {name}, not an option; give it "
                                 f"on the command line", path=path)
            close = difflib.get_close_matches(flag, list(options), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else \
                f"; its options are {', '.join(sorted(options))}"
            raise UsageError(f"unknown key {key!r}: {name} has no --{flag}{hint}", path=path)
        if p.name in values:
            raise UsageError(f"key {key!r} given twice (as {flag} and {flag.replace('-', '_')})",
                             path=path)
        values[p.name] = _check(path, key, value, hints.get(p.name, str), bool(p.multiple))
    return values


def _read(path: Path, saved: Optional[Saved], name: str) -> dict[str, Any]:
    manifest_path = path / MANIFEST if path.is_dir() else path
    if path.is_dir() and not manifest_path.is_file():
        raise InputError(f"--config: a directory without {MANIFEST} (not a holodex artefact); give "
                         f"a .toml or .json file or an artefact", path=path)
    try:
        text = manifest_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("--config: no such file", path=path) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"--config: unreadable ({getattr(e, 'strerror', None) or e})",
                         path=manifest_path) from None
    if manifest_path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except ValueError as e:
            raise InputError(f"--config: invalid JSON: {e}", path=manifest_path) from None
        if not isinstance(data, dict):
            raise InputError("--config: expected a JSON object of option names", path=manifest_path)
        if "kind" in data and "format_version" in data:
            return from_manifest(manifest_path, data, saved, name)
        return data
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"--config: invalid TOML: {e}", path=manifest_path) from None


def section(manifest: dict, dotted: str) -> Any:
    value: Any = manifest
    for part in dotted.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


def from_manifest(path: Path, manifest: dict, saved: Optional[Saved], name: str) -> dict[str, Any]:
    """A manifest's saved config as {option name: value}, through ``saved``'s table."""
    kind = manifest.get("kind")
    if saved is None:
        raise UsageError(f"--config: a holodex {kind} manifest, but {name} keeps no saved config "
                         f"to read back; give a .toml or .json file", path=path)
    if kind != saved.kind:
        raise UsageError(f"--config: a holodex {kind} manifest; {name} reads saved {saved.kind} "
                         f"configs", path=path)
    cfg = section(manifest, saved.section) if saved.section else {}
    if not isinstance(cfg, dict):
        raise InputError(f"--config: this {kind} has no saved {saved.section!r} config (not made "
                         f"by {name}?)", path=path)
    out: dict[str, Any] = {}
    flat = _flatten(cfg, saved)
    for field, value in flat:
        if field in saved.ignore:
            continue
        if field in saved.fixed:
            if value != saved.fixed[field] and value not in saved.superseded.get(field, ()):
                raise UsageError(f"--config: saved field {saved.section}.{field} is {value!r}, which "
                                 f"no option of {name} sets (it always uses "
                                 f"{saved.fixed[field]!r})", path=path)
            continue
        entry = saved.fields.get(field)
        if entry is None:
            raise UsageError(f"--config: saved field {saved.section}.{field} has no option of "
                             f"{name}", path=path)
        flag, convert = (entry, None) if isinstance(entry, str) else entry
        if convert is not None:
            try:
                value = convert(value, cfg)
            except (ValueError, TypeError, AttributeError) as e:
                raise UsageError(f"--config: saved field {saved.section}.{field} = {value!r} cannot "
                                 f"be given as --{flag} ({e})", path=path) from None
        if value is not None and value != []:
            out[flag] = value
    saved_fields = {f for f, _ in flat}
    for field, value in saved.absent.items():
        if field not in saved_fields:
            entry = saved.fields[field]
            out[entry if isinstance(entry, str) else entry[0]] = value
    return out


def _flatten(cfg: dict, saved: Saved, prefix: str = "") -> list[tuple[str, Any]]:
    known = set(saved.fields) | set(saved.ignore) | set(saved.fixed)
    out = []
    for k, v in cfg.items():
        field = f"{prefix}{k}"
        if field not in known and isinstance(v, dict) and any(n.startswith(field + ".") for n in known):
            out.extend(_flatten(v, saved, field + "."))
        else:
            out.append((field, v))
    return out


# -- types ----------------------------------------------------------------------------------------

def _describe(value: Any) -> str:
    kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(value), type(value).__name__)
    if isinstance(value, (str, int, float, bool)):
        return f"{json.dumps(value)} ({kind})"
    return kind


def _check(path: Path, key: str, value: Any, hint: Any, multiple: bool) -> Any:
    """``value`` as the option of type ``hint`` takes it; UsageError naming file and key."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is Union and type(None) in args:
        hint = next(a for a in args if a is not type(None))
    if multiple or typing.get_origin(hint) in (list, tuple):
        item = (typing.get_args(hint) or (str,))[0]
        items = value if isinstance(value, list) else [value]
        return [_scalar(path, f"{key}[{i}]" if isinstance(value, list) else key, v, item)
                for i, v in enumerate(items)]
    return _scalar(path, key, value, hint)


def _scalar(path: Path, key: str, value: Any, hint: Any) -> Any:
    if hint is bool:
        ok, want = isinstance(value, bool), "true or false"
    elif hint is int:
        ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif hint is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        want = "a number"
        value = float(value) if ok else value
    else:  # str, Path
        ok, want = isinstance(value, str), "a string" if hint is str else "a path (a string)"
    if not ok:
        raise UsageError(f"key {key!r}: expected {want}, got {_describe(value)}", path=path)
    return value
