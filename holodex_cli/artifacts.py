"""Artefact directories: manifests, format versions, hashes and atomic writes.

Every artefact (dataset, encoder, index, policy bundle, sweep, report) is a directory with a
``manifest.json`` naming its ``kind``, ``format_version``, what made it and from what. Writes go
to a temporary sibling directory that is renamed into place only when complete, so a killed
command leaves either the old artefact or none.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import platform
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable, Iterator

from holodex_cli import __version__
from holodex_cli.errors import (FormatVersionError, InputError, IntegrityError, OutputBusyError,
                                OutputExistsError, UsageError)

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

MANIFEST = "manifest.json"
MANIFEST_SEAL = "manifest.sha256"  # sha256 of manifest.json (sha256sum format), where written
NAME_MAX = 255
log = logging.getLogger(__name__)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish_mode(path: Path, directory: bool) -> None:
    """mkstemp/mkdtemp create 0600/0700 entries; give artefacts the usual umask-based modes."""
    os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def to_jsonable(obj: Any) -> Any:
    """Dataclasses, paths, numpy scalars/arrays and tuples to plain JSON types."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):  # numpy scalars and arrays
        return obj.tolist()
    return obj


def versions() -> dict[str, str]:
    """Versions of the interpreter and the libraries that shape results."""
    out = {"holodex": __version__, "python": platform.python_version()}
    for name in ("numpy", "torch", "torchvision", "faiss", "mcap", "cv2", "mujoco"):
        mod = sys.modules.get(name)
        if mod is not None:
            out[name] = str(getattr(mod, "__version__", "unknown"))
    return out


def provenance(command: str | None = None, inputs: dict[str, str | os.PathLike] | None = None,
               hash_inputs: bool = True) -> dict[str, Any]:
    """What made an artefact: command line, time, versions, and inputs with sha256.

    ``inputs`` maps a role to a file or artefact directory; a directory is identified by
    the sha256 of its manifest.
    """
    entries = {}
    for role, p in (inputs or {}).items():
        p = Path(p)
        entry: dict[str, Any] = {"path": str(p.resolve())}
        if hash_inputs:
            target = p / MANIFEST if p.is_dir() else p
            if target.exists():
                entry["sha256"] = sha256_file(target)
        entries[role] = entry
    return {
        "command": command if command is not None else " ".join(sys.argv),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "versions": versions(),
        "inputs": entries,
    }


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb") -> Iterator[Any]:
    """Open a temporary sibling of ``path`` for writing; rename it into place on success.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        _publish_mode(Path(tmp), directory=False)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Write JSON atomically (temp file + rename in the same directory)."""
    with atomic_file(path, "w") as f:
        json.dump(to_jsonable(data), f, indent=2, sort_keys=False)
        f.write("\n")


def write_manifest(directory: str | os.PathLike, kind: str, format_version: int,
                   **fields: Any) -> dict[str, Any]:
    manifest = {"kind": kind, "format_version": format_version, **fields}
    write_json(Path(directory) / MANIFEST, manifest)
    return manifest


def read_manifest(directory: str | os.PathLike, kind: str,
                  supported_versions: tuple[int, ...]) -> dict[str, Any]:
    """Read and check an artefact's manifest: right kind, a version this code can load."""
    directory = Path(directory)
    path = directory / MANIFEST
    if not directory.exists():
        raise InputError(f"no such {kind}", path=directory)
    if not path.is_file():
        raise InputError(f"not a holodex {kind} (no {MANIFEST})", path=directory)
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"unreadable manifest: {e}", path=path) from None
    if manifest.get("kind") != kind:
        raise InputError(f"is a holodex {manifest.get('kind')!r}, expected a {kind}", path=directory)
    version = manifest.get("format_version")
    if version not in supported_versions:
        raise FormatVersionError(
            f"{kind} format version {version} is not supported by holodex {__version__} "
            f"(supported: {', '.join(map(str, supported_versions))}); re-create it with this version",
            path=directory)
    return manifest


def refuse_output_over_inputs(out: str | os.PathLike, inputs: Iterable[Any],
                              option: str = "--out", folders: Iterable[Any] = ()) -> None:
    """UsageError when ``out`` is, contains or lies inside one of ``inputs`` (None skipped), or
    is or contains one of ``folders`` (folders of inputs: ``out`` may lie inside those, as long
    as it overlaps no input in them). Call it before anything is written or deleted."""
    o = Path(os.path.abspath(out)).resolve()
    for given, inside_ok in [*((p, False) for p in inputs), *((p, True) for p in folders)]:
        if given is None:
            continue
        i = Path(os.path.abspath(given)).resolve()
        same = o == i
        with contextlib.suppress(OSError):
            same = same or (o.exists() and i.exists() and os.path.samefile(o, i))
        how = ("is" if same else "contains" if i.is_relative_to(o)
               else "lies inside" if o.is_relative_to(i) and not inside_ok else None)
        if how:
            raise UsageError(f"{option} {out} {how} the input {given}; choose an {option} outside "
                             f"the command's inputs (nothing was changed)")


def check_output_path(out: str | os.PathLike, option: str = "--out") -> Path:
    """UsageError for an ``out`` that can never be written: a file as parent, an over-long name."""
    out = Path(out)
    if out.name in ("", ".", ".."):
        raise UsageError(f"{option} {out}: name a new directory (e.g. {option} runs/dataset), "
                         f"not the current or a parent one")
    if len(os.fsencode(out.name)) > NAME_MAX - 40:  # room for ".NAME.PID.XXXXXXXX.partial"
        raise UsageError(f"{option} {out}: the name is {len(os.fsencode(out.name))} bytes, longer "
                         f"than this tool allows ({NAME_MAX - 40}); choose a shorter name")
    for parent in Path(os.path.abspath(out)).parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"{option} {out}: {parent} is a file, not a directory; choose "
                                 f"an {option} in a directory")
            break
    return out


def _identity(out: Path) -> tuple | None:
    """What an existing artefact is (directory and manifest inode + mtime), None if absent."""
    try:
        st = os.lstat(out)
    except FileNotFoundError:
        return None
    ident: tuple = (st.st_dev, st.st_ino)
    with contextlib.suppress(OSError):
        m = os.stat(out / MANIFEST)
        ident += (m.st_ino, m.st_mtime_ns, m.st_size)
    return ident


_held_locks: dict[str, dict[str, Any]] = {}  # resolved --out -> {"count", "identity"} (this process)


@contextlib.contextmanager
def output_lock(out: str | os.PathLike) -> Iterator[None]:
    """Hold ``.NAME.lock`` beside ``out`` for the whole command; a second process writing the
    same ``out`` fails fast with OutputBusyError (exit 4). Re-entrant within one process; the
    lock dies with its process (flock), and its file is removed on release."""
    out = check_output_path(out)
    key = os.path.abspath(out)
    if key in _held_locks:
        _held_locks[key]["count"] += 1
        try:
            yield
        finally:
            _held_locks[key]["count"] -= 1
        return
    lock = out.parent / f".{out.name}.lock"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd = _acquire(out, lock)
    except PermissionError as e:
        raise UsageError(f"--out {out}: cannot create files in {out.parent} ({e.strerror}); "
                         f"choose a writable place") from None
    try:
        remove_stale_partials(out)
    except BaseException:
        os.close(fd)
        raise
    _held_locks[key] = {"count": 1, "identity": _identity(out)}
    try:
        yield
    finally:
        del _held_locks[key]
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)


def _acquire(out: Path, lock: Path) -> int:
    if fcntl is None:  # no flock (Windows): no lock, the final rename still refuses to replace
        return os.open(os.devnull, os.O_RDONLY)
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.read(fd, 32).decode(errors="replace").strip()
            os.close(fd)
            raise OutputBusyError(out, int(pid) if pid.isdigit() else None, lock) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:  # else the holder removed it between our open and flock: take the new one
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            return fd
        os.close(fd)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def remove_stale_partials(out: str | os.PathLike) -> list[Path]:
    """Remove ``.NAME.PID.XXXX.partial`` / ``.old`` siblings of ``out`` left by dead processes
    (call with the output lock held; ``output_lock`` does). An old artefact that a run killed
    mid-replace had moved aside is put back when ``out`` is missing. Returns what was removed;
    ones without a pid are logged by name."""
    out = Path(out)
    pattern = re.compile(r"^\." + re.escape(out.name) + r"\.(?:(\d+)\.)?[a-z0-9_]+\.(partial|old)$")
    removed = []
    if not out.parent.is_dir():
        return removed
    for p in out.parent.iterdir():
        m = pattern.match(p.name)
        if not m or not p.is_dir():
            continue
        pid = int(m.group(1)) if m.group(1) else None
        if pid is not None and pid != os.getpid() and not _pid_alive(pid):
            if m.group(2) == "old" and (p / "old").exists() and not os.path.lexists(out):
                os.rename(p / "old", out)
                log.warning("restored %s, which an interrupted run (pid %d) had moved aside", out, pid)
            shutil.rmtree(p, ignore_errors=True)
            log.info("removed %s, left by an interrupted holodex run (pid %d)", p, pid)
            removed.append(p)
        elif pid is None:
            log.warning("%s looks like the leftover of an interrupted run; remove it if no "
                        "holodex is writing %s", p, out)
    return removed


@contextlib.contextmanager
def atomic_directory(out: str | os.PathLike, overwrite: bool = False,
                     inputs: Iterable[Any] = (), folders: Iterable[Any] = ()) -> Iterator[Path]:
    """Yield a temporary sibling directory that replaces ``out`` only on success.

    ``out`` may not be, contain or lie inside ``inputs`` (see refuse_output_over_inputs). The output lock is held
    throughout (OutputBusyError when another process writes ``out``); stale partial
    directories of dead runs are removed first. On any exception (or KeyboardInterrupt) the
    temporary directory is removed and ``out`` is left untouched. With ``overwrite`` an existing
    ``out`` is replaced only after the new one is complete, and only if it is still the one
    that was there when the lock was taken: an artefact that appeared (or changed) while the
    command ran is never replaced (OutputExistsError).
    """
    out = Path(out)
    refuse_output_over_inputs(out, inputs, folders=folders)
    with output_lock(out):
        before = _held_locks[os.path.abspath(out)]["identity"]
        if out.exists() and not overwrite:
            raise OutputExistsError(out)
        tag = f".{out.name}.{os.getpid()}."
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=tag, suffix=".partial"))
        try:
            yield tmp
            _publish_mode(tmp, directory=True)
            if _identity(out) != before:
                raise OutputExistsError(out, "appeared or changed while this command ran (another "
                                             "process wrote it); it was not replaced: check it, "
                                             "then rerun")
            if before is not None:
                trash = Path(tempfile.mkdtemp(dir=out.parent, prefix=tag, suffix=".old"))
                os.replace(out, trash / "old")
                os.replace(tmp, out)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                try:
                    os.rename(tmp, out)  # never replaces a non-empty directory
                except OSError:
                    if out.exists():
                        raise OutputExistsError(out, "appeared while this command ran; it was not "
                                                     "replaced: check it, then rerun") from None
                    raise
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def hash_tree(directory: str | os.PathLike,
              exclude: tuple[str, ...] = (MANIFEST, MANIFEST_SEAL)) -> dict[str, str]:
    """sha256 of every file under ``directory`` (relative posix path -> digest)."""
    directory = Path(directory)
    return {
        p.relative_to(directory).as_posix(): sha256_file(p)
        for p in sorted(directory.rglob("*"))
        if p.is_file() and p.relative_to(directory).as_posix() not in exclude
    }


def verify_files(directory: str | os.PathLike, files: dict[str, str], what: str, fix: str,
                 error: type[IntegrityError] = IntegrityError) -> None:
    """Every file listed (relative path -> sha256) must exist and match, else ``error``."""
    directory = Path(directory)
    for rel, digest in files.items():
        p = directory / rel
        if not p.is_file():
            raise error(f"{what} file {rel} is missing; {fix}", path=directory)
        if sha256_file(p) != digest:
            raise error(f"{what} file {rel} failed its sha256 check (altered or damaged); {fix}",
                        path=directory)


def manifest_digest(manifest: dict[str, Any]) -> str:
    """sha256 of a manifest's content but its ``files`` list (which the files themselves check),
    as canonical JSON (sorted keys, no spaces)."""
    body = {k: v for k, v in manifest.items() if k != "files"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"),
                                     ensure_ascii=False).encode()).hexdigest()


def seal_manifest(directory: str | os.PathLike) -> str:
    """Record the manifest's digest beside it (``manifest.sha256``), so that the manifest's own
    content (options, preprocessing, file paths) is covered by the integrity check."""
    digest = manifest_digest(json.loads((Path(directory) / MANIFEST).read_text()))
    write_json(Path(directory) / MANIFEST_SEAL, {
        "manifest_sha256": digest,
        "covers": f"{MANIFEST} but its files list, as JSON with sorted keys and no spaces"})
    return digest


def check_manifest_seal(directory: str | os.PathLike, manifest: dict[str, Any], what: str,
                        fix: str, error: type[IntegrityError] = IntegrityError) -> None:
    """``manifest`` must match the digest in ``manifest.sha256``, else ``error``."""
    directory = Path(directory)
    seal = directory / MANIFEST_SEAL
    if not seal.is_file():
        raise error(f"{what} has no {MANIFEST_SEAL} (its manifest is not covered); {fix}", path=directory)
    try:
        want = json.loads(seal.read_text())["manifest_sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        want = None
    if want != manifest_digest(manifest):
        raise error(f"{what} {MANIFEST} failed its check against {MANIFEST_SEAL} (altered or "
                    f"damaged); {fix}", path=directory)


def artefact_file(directory: str | os.PathLike, rel: Any, listed: Any = None, *, what: str,
                  fix: str, error: type[InputError] = InputError) -> Path:
    """The file a manifest names, as a path inside ``directory``: a relative posix path without
    ``..`` that resolves (symlinks followed) inside it and, with ``listed``, is one of the
    hashed files; otherwise ``error`` (a manifest cannot make a loader read elsewhere)."""
    directory = Path(directory)
    parts = rel.split("/") if isinstance(rel, str) else None
    if (not parts or rel.startswith("/") or "\\" in rel or ":" in parts[0]
            or any(p in ("", ".", "..") for p in parts)):
        raise error(f"{what} manifest names the file {rel!r}, which is not a plain relative path "
                    f"inside the {what}; {fix}", path=directory)
    path = directory.joinpath(*parts)
    if not path.resolve().is_relative_to(directory.resolve()):
        raise error(f"{what} file {rel} resolves outside the {what} (a link to "
                    f"{path.resolve()}); {fix}", path=directory)
    if listed is not None and rel not in listed:
        raise error(f"{what} manifest names the file {rel}, which is not among its hashed files; "
                    f"{fix}", path=directory)
    return path
