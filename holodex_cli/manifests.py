"""Artefact manifests and what they vouch for: JSON, provenance, sha256 lists and the seal.

Every artefact (dataset, encoder, index, policy bundle, sweep, report) is a directory with a
``manifest.json`` naming its ``kind``, ``format_version``, what made it and from what, and the
sha256 of its files; ``manifest.sha256`` (the seal, where written) covers the manifest's own
content. Loaders read only files the manifest names that resolve inside the artefact and are
on its hash list (``artefact_file``). Single files are written atomically (``atomic_file``);
whole directories, output locks and partial-directory cleanup are in ``holodex_cli.artifacts``,
which re-exports everything here. Stdlib only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import platform
import secrets
import sys
import time
from pathlib import Path
from typing import Any, Iterator

from holodex_cli import __version__
from holodex_cli.errors import FormatVersionError, InputError, IntegrityError
from holodex_cli.words import article

MANIFEST = "manifest.json"
MANIFEST_SEAL = "manifest.sha256"  # sha256 of manifest.json (sha256sum format), where written


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish_mode(path: Path, directory: bool) -> None:
    """Temporary entries are created 0600/0700; give artefacts the usual umask-based modes."""
    os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


def temp_sibling(parent: Path, prefix: str, suffix: str) -> Path:
    """A fresh name for a temporary entry in ``parent``; nothing is created.

    Callers create it inside their ``try`` so that a signal arriving just after the creation
    still finds the name to remove (``tempfile.mkdtemp`` returns it only after creating it,
    leaving a window where an interrupt leaks the entry)."""
    return parent / f"{prefix}{secrets.token_hex(4)}{suffix}"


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
    tmp = temp_sibling(path.parent, f".{path.name}.", ".tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o600)
        with os.fdopen(fd, mode) as f:
            yield f
        _publish_mode(tmp, directory=False)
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


def load_manifest(directory: str | os.PathLike, what: str = "artefact") -> dict[str, Any]:
    """An artefact directory's manifest as JSON, unchecked; ``what`` names it in errors."""
    directory = Path(directory)
    path = directory / MANIFEST
    if not directory.exists():
        raise InputError(f"no such {what}", path=directory)
    if not path.is_file():
        raise InputError(f"not a holodex {what} (no {MANIFEST})", path=directory)
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"unreadable manifest: {e}", path=path) from None
    if not isinstance(manifest, dict):
        raise InputError("unreadable manifest: not a JSON object", path=path)
    return manifest


def read_manifest(directory: str | os.PathLike, kind: str,
                  supported_versions: tuple[int, ...]) -> dict[str, Any]:
    """Read and check an artefact's manifest: right kind, a version this code can load."""
    directory = Path(directory)
    manifest = load_manifest(directory, kind)
    if manifest.get("kind") != kind:
        raise InputError(f"is a holodex {manifest.get('kind')!r}, expected {article(kind)}", path=directory)
    version = manifest.get("format_version")
    if version not in supported_versions:
        raise FormatVersionError(
            f"{kind} format version {version} is not supported by holodex {__version__} "
            f"(supported: {', '.join(map(str, supported_versions))}); re-create it with this version",
            path=directory)
    return manifest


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


# What a manifest or file records about a run rather than about its result (when and how it ran,
# its speed, where it wrote, its inputs as the user spelled the paths): not in content_digest.
# Dotted manifest fields, per artefact kind ("*": every kind), and files of the artefact.
VOLATILE_FIELDS = {
    "*": ("provenance", "timing"),
    "encoder": ("config.out", "config.dataset", "config.pretrained", "training.images_per_s",
                "config.checkpoint_every", "config.keep_checkpoints"),  # (resume-free: no effect)
    "policy": ("config.index",),
}
VOLATILE_FILES = {
    "encoder": ("curve.csv", "curve.json"),  # each row's images_per_s
    # torch.export writes a random serialization id and Python object ids into the program; its
    # weights are backbone.pt's and its graph is checked against encoder.onnx at export
    "policy": ("encoder/encoder.pt2",),
}


def content_digest(directory: str | os.PathLike) -> str:
    """sha256 of what an artefact holds: every file's sha256 (but the manifest, its seal and
    the kind's VOLATILE_FILES) and the manifest without its VOLATILE_FIELDS, as canonical JSON.
    Two runs of a deterministic stage on the same inputs give the same digest."""
    directory = Path(directory)
    manifest = json.loads((directory / MANIFEST).read_text())
    kind = manifest.get("kind")
    for dotted in (*VOLATILE_FIELDS["*"], *VOLATILE_FIELDS.get(kind, ())):
        *parents, last = dotted.split(".")
        node: Any = manifest
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(last, None)
    skip = (MANIFEST, MANIFEST_SEAL, *VOLATILE_FILES.get(kind, ()))
    if isinstance(manifest.get("files"), dict):  # the manifest's own hash list of them
        for rel in skip:
            manifest["files"].pop(rel, None)
    body = {"manifest": manifest, "files": hash_tree(directory, exclude=skip)}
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
