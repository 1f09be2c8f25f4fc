"""Writing artefact directories: atomic replacement, output locks, stale partials, --out checks.

Writes go to a temporary sibling directory (``.NAME.PID.XXXX.partial``) that is renamed into
place only when complete, so a killed command leaves either the old artefact or none
(``atomic_directory``; SIGINT/SIGTERM wait while an old artefact is swapped out and removed). ``output_lock`` holds ``.NAME.lock`` for a whole command so that a second
run to the same ``--out`` fails fast, and removes partials that dead runs left behind. An
``--out`` that is, contains or lies inside one of the command's inputs is refused before
anything is written (``refuse_output_over_inputs``, exit 3).

Manifests, hashes, provenance and the seal live in ``holodex_cli.manifests``; they are
re-exported here, so ``from holodex_cli.artifacts import write_manifest`` keeps working.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
import signal
import threading
from pathlib import Path
from typing import Any, Iterable, Iterator

from holodex_cli.errors import OutputBusyError, OutputExistsError, UsageError
from holodex_cli.manifests import (MANIFEST, MANIFEST_SEAL, _publish_mode, artefact_file,  # noqa: F401
                                   atomic_file, check_manifest_seal, content_digest, hash_tree,
                                   manifest_digest, provenance, read_manifest, seal_manifest,
                                   sha256_file, temp_sibling, to_jsonable, verify_files, versions,
                                   write_json, write_manifest)

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

NAME_MAX = 255
log = logging.getLogger(__name__)


def refuse_output_over_inputs(out: str | os.PathLike, inputs: Iterable[Any],
                              option: str = "`out`", folders: Iterable[Any] = ()) -> None:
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


def check_output_path(out: str | os.PathLike, option: str = "`out`") -> Path:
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


def check_new_output(out: str | os.PathLike, overwrite: bool = False, inputs: Iterable[Any] = (),
                     option: str = "`out`", folders: Iterable[Any] = ()) -> Path:
    """Every check on ``out`` that can be made before a command's work, so that it fails in a
    second rather than after the work: ``out`` over an input or never writable (UsageError,
    exit 3; ``refuse_output_over_inputs``, ``check_output_path``), or already there without
    ``overwrite`` (OutputExistsError, exit 4). ``atomic_directory`` checks again at the end."""
    refuse_output_over_inputs(out, inputs, option=option, folders=folders)
    out = check_output_path(out, option)
    if os.path.lexists(out) and not overwrite:
        raise OutputExistsError(out)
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
        raise UsageError(f"`out` {out}: cannot create files in {out.parent} ({e.strerror}); "
                         f"choose a writable place") from None
    try:  # from here on any exit, a signal's included, removes the lock file
        remove_stale_partials(out)
        _held_locks[key] = {"count": 1, "identity": _identity(out)}
        yield
    finally:
        _held_locks.pop(key, None)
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
        except BaseException:  # a signal while taking it: leave no lock file of ours behind
            _release(lock, fd)
            raise
        try:
            try:
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if same:  # else the holder removed it between our open and flock: take the new one
                os.ftruncate(fd, 0)
                os.write(fd, str(os.getpid()).encode())
                return fd
        except BaseException:
            _release(lock, fd)
            raise
        os.close(fd)


def _release(lock: Path, fd: int) -> None:
    """Remove ``lock`` if this process holds it (or nobody does), then close ``fd``."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # held by us already: succeeds
        if os.fstat(fd).st_ino == os.stat(lock).st_ino:
            os.unlink(lock)
    except OSError:  # another process holds it, or it is gone
        pass
    finally:
        with contextlib.suppress(OSError):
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


HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT/SIGTERM for a short step that must not stop half-way (an old artefact moved
    aside and being removed); the first that came is delivered to the handler it was meant for
    once the step is over. Outside the main thread (no handlers can be set there) it holds nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    previous: dict[int, Any] = {}
    try:
        for s in HELD_SIGNALS:
            previous[s] = signal.signal(s, lambda signum, frame: came.append(signum))
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        if came:
            signal.raise_signal(came[0])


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
        tmp = temp_sibling(out.parent, tag, ".partial")
        try:  # created inside the try: a signal just after mkdir still removes it
            os.mkdir(tmp, 0o700)
            yield tmp
            _publish_mode(tmp, directory=True)
            if _identity(out) != before:
                raise OutputExistsError(out, "appeared or changed while this command ran (another "
                                             "process wrote it); it was not replaced: check it, "
                                             "then rerun")
            if before is not None:
                with signals_held():  # the swap and the old one's removal finish, then the signal
                    trash = temp_sibling(out.parent, tag, ".old")
                    try:
                        os.mkdir(trash, 0o700)
                        os.replace(out, trash / "old")
                        os.replace(tmp, out)
                    except BaseException:  # the second rename failed: put the old one back
                        if not os.path.lexists(out) and (trash / "old").exists():
                            os.replace(trash / "old", out)
                        raise
                    finally:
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
