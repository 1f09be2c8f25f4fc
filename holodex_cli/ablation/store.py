"""The sweep directory: one atomic JSON file per finished cell, caches, results, merging.

Layout::

    manifest.json            kind "sweep": config, protocol fingerprint, dataset, splits
    cells/<cell id>.json     one finished cell (written atomically; its presence = done)
    encoders/<algo>-s<seed>/ trained encoders (cache: a rerun does not train them again)
    embeddings/<name>.npy    one embedding per dataset row, per encoder (cache)
    curves/<algo>-s<seed>.json   encoder training curves (for the report)
    neighbours/<cell id>.npz held-out frames and their retrieved neighbours (for the report)
    results.json             every cell, regenerated at the end of each run and by merge

A sweep is a work directory rather than a one-shot artefact: it is created atomically, then
filled cell by cell, so a killed run loses at most the cell in progress, and shards running at
the same time (on a shared file system) can write into one directory.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from holodex_cli.artefact_kinds import SWEEP
from holodex_cli.artifacts import MANIFEST, atomic_directory, atomic_file, to_jsonable, write_json
from holodex_cli.errors import InputError, OutputExistsError, UsageError

log = logging.getLogger(__name__)

RESULTS = "results.json"
SUBDIRS = ("cells", "encoders", "embeddings", "curves", "neighbours")


class SweepStore:
    def __init__(self, path: str | Path, manifest: dict[str, Any]):
        self.path = Path(path)
        self.manifest = manifest

    # -- creation / opening ------------------------------------------------------------------
    @classmethod
    def create_or_resume(cls, out: str | Path, manifest_fields: dict[str, Any], *,
                         overwrite: bool = False) -> tuple["SweepStore", bool]:
        """(store, resumed). A new directory is created atomically; an existing sweep must have
        the same protocol fingerprint and dataset, else the error says how to proceed."""
        out = Path(out)
        if out.exists() and not overwrite:
            if not (out / MANIFEST).is_file() and out.is_dir() and not any(out.iterdir()):
                out.rmdir()  # an empty directory is as good as none
            else:
                store = cls.open(out)
                store._check_compatible(manifest_fields)
                manifest = dict(store.manifest)
                manifest["config"] = manifest_fields.get("config", manifest.get("config"))
                manifest["provenance"] = manifest_fields.get("provenance")
                # a rerun may extend the grid: more seeds, more dataset sizes
                manifest["splits"] = {**manifest.get("splits", {}),
                                      **manifest_fields.get("splits", {})}
                sizes = {s["demos"]: s for s in manifest.get("sizes", [])}
                sizes.update({s["demos"]: s for s in manifest_fields.get("sizes", [])})
                manifest["sizes"] = [sizes[d] for d in sorted(sizes)]
                write_json(out / MANIFEST, manifest)
                store.manifest = manifest
                return store, True
        try:
            with atomic_directory(out, overwrite=overwrite) as tmp:
                for sub in SUBDIRS:
                    (tmp / sub).mkdir()
                manifest = SWEEP.write_manifest(tmp, **manifest_fields)
        except OSError:
            if out.exists():  # another shard created it at the same moment
                return cls.create_or_resume(out, manifest_fields, overwrite=False)
            raise
        return cls(out, manifest), False

    @classmethod
    def open(cls, path: str | Path) -> "SweepStore":
        manifest = SWEEP.read_manifest(path)
        return cls(path, manifest)

    def _check_compatible(self, fields: dict[str, Any]) -> None:
        mine, theirs = self.manifest.get("protocol_fingerprint"), fields.get("protocol_fingerprint")
        if mine != theirs:
            changed = _diff(self.manifest.get("protocol", {}), fields.get("protocol", {}))
            raise UsageError(f"this sweep was run with different protocol settings ({changed}); "
                             f"use another `out`, or `overwrite` to start it again", path=self.path)
        a = self.manifest.get("dataset", {}).get("sha256")
        b = fields.get("dataset", {}).get("sha256")
        if a and b and a != b:
            raise UsageError("this sweep was run on a different dataset "
                             f"({self.manifest['dataset'].get('path')}); use another `out`",
                             path=self.path)

    # -- cells ---------------------------------------------------------------------------------
    def cell_path(self, cell_id: str) -> Path:
        return self.path / "cells" / f"{cell_id}.json"

    def has_cell(self, cell_id: str) -> bool:
        return self.cell_path(cell_id).is_file()

    def write_cell(self, record: dict[str, Any]) -> None:
        write_json(self.cell_path(record["id"]), record)

    def cells(self) -> list[dict[str, Any]]:
        return read_cells(self.path)

    # -- caches --------------------------------------------------------------------------------
    def encoder_dir(self, name: str) -> Path:
        return self.path / "encoders" / name

    def embeddings_path(self, name: str) -> Path:
        return self.path / "embeddings" / f"{name}.npy"

    def load_embeddings(self, name: str, rows: int, key: str) -> np.ndarray | None:
        """Cached embeddings of ``name`` if they were made by the encoder ``key`` identifies."""
        p = self.embeddings_path(name)
        key_file = p.with_suffix(".key")
        if not p.is_file() or not key_file.is_file() or key_file.read_text().strip() != key:
            return None
        try:
            arr = np.load(p)
        except (OSError, ValueError):
            return None
        return arr if arr.ndim == 2 and arr.shape[0] == rows else None

    def save_embeddings(self, name: str, embeddings: np.ndarray, key: str) -> None:
        p = self.embeddings_path(name)
        with atomic_file(p, "wb") as f:
            np.save(f, np.ascontiguousarray(embeddings, dtype=np.float32))
        with atomic_file(p.with_suffix(".key"), "w") as f:
            f.write(key + "\n")

    def write_curve(self, name: str, curve: Any) -> None:
        write_json(self.path / "curves" / f"{name}.json", curve)

    def write_neighbours(self, cell_id: str, **arrays: np.ndarray) -> str:
        p = self.path / "neighbours" / f"{cell_id}.npz"
        with atomic_file(p, "wb") as f:
            np.savez_compressed(f, **arrays)
        return p.relative_to(self.path).as_posix()

    def write_results(self, **extra: Any) -> Path:
        return write_results(self.path, self.manifest, self.cells(), **extra)


def _diff(a: dict[str, Any], b: dict[str, Any]) -> str:
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    return ", ".join(f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in keys[:4]) or "unknown"


def read_cells(path: str | Path) -> list[dict[str, Any]]:
    out = []
    for p in sorted((Path(path) / "cells").glob("*.json")):
        try:
            out.append(json.loads(p.read_text()))
        except (OSError, ValueError) as e:
            raise InputError(f"unreadable cell file: {e}; delete it and rerun to recompute it",
                             path=p) from None
    return out


def write_results(path: Path, manifest: dict[str, Any], cells: list[dict[str, Any]],
                  **extra: Any) -> Path:
    results = {"kind": "sweep-results", "config": manifest.get("config"),
               "protocol_fingerprint": manifest.get("protocol_fingerprint"),
               "dataset": manifest.get("dataset"), "splits": manifest.get("splits"),
               "sim": manifest.get("sim"), "cells": sorted(cells, key=lambda c: c["id"]),
               **to_jsonable(extra)}
    write_json(path / RESULTS, results)
    return path / RESULTS


@dataclass
class SweepResults:
    """Everything the report needs from one or more sweep directories."""

    paths: list[Path]
    manifest: dict[str, Any]
    cells: list[dict[str, Any]]
    curves: dict[str, Any]  # "<algo>-s<seed>" -> curve (as the encoder stored it)

    def file(self, relative: str) -> Path | None:
        for p in self.paths:
            if (p / relative).is_file():
                return p / relative
        return None


def load_sweep(paths: Iterable[str | Path]) -> SweepResults:
    """Cells and curves of one or more sweeps of the same protocol (shards are merged)."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise UsageError("no sweep directory given")
    stores = [SweepStore.open(p) for p in paths]
    first = stores[0].manifest
    for s in stores[1:]:
        if s.manifest.get("protocol_fingerprint") != first.get("protocol_fingerprint"):
            raise UsageError(f"sweeps have different protocol settings "
                             f"({_diff(first.get('protocol', {}), s.manifest.get('protocol', {}))}); "
                             f"only shards of one sweep can be combined", path=s.path)
        a, b = first.get("dataset", {}).get("sha256"), s.manifest.get("dataset", {}).get("sha256")
        if a and b and a != b:
            raise UsageError("sweeps were run on different datasets", path=s.path)
    cells: dict[str, dict[str, Any]] = {}
    curves: dict[str, Any] = {}
    for s in stores:
        for c in s.cells():
            if c["id"] in cells and cells[c["id"]].get("mse") != c.get("mse"):
                log.warning("cell %s differs between sweeps; keeping the one from %s",
                            c["id"], cells[c["id"]].get("_source"))
            cells.setdefault(c["id"], {**c, "_source": str(s.path)})
        for p in sorted((s.path / "curves").glob("*.json")):
            curves.setdefault(p.stem, json.loads(p.read_text()))
    ordered = [{k: v for k, v in c.items() if k != "_source"}
               for c in sorted(cells.values(), key=lambda c: c["id"])]
    return SweepResults(paths=paths, manifest=first, cells=ordered, curves=curves)


def merge_sweeps(sources: Iterable[str | Path], out: str | Path, *, overwrite: bool = False,
                 command: str | None = None) -> dict[str, Any]:
    """Combine shard directories into one sweep (cells, curves, neighbour strips; no caches)."""
    from holodex_cli.artifacts import provenance

    sources = [Path(p) for p in sources]
    out = Path(out)
    if out.resolve() in {p.resolve() for p in sources}:
        raise UsageError("`out` must be a new directory, not one of the shards", path=out)
    if out.exists() and not overwrite:
        raise OutputExistsError(out)
    merged = load_sweep(sources)
    with atomic_directory(out, overwrite=overwrite) as tmp:
        for sub in SUBDIRS:
            (tmp / sub).mkdir()
        for src in sources:
            for sub in ("curves", "neighbours"):
                for p in sorted((src / sub).glob("*")):
                    if p.is_file() and not (tmp / sub / p.name).exists():
                        shutil.copy2(p, tmp / sub / p.name)
        for c in merged.cells:
            write_json(tmp / "cells" / f"{c['id']}.json", c)
        fields = {k: v for k, v in merged.manifest.items() if k not in ("kind", "format_version")}
        fields["merged_from"] = [str(p.resolve()) for p in sources]
        fields["provenance"] = provenance(command, {f"shard_{i}": p for i, p in enumerate(sources)})
        manifest = SWEEP.write_manifest(tmp, **fields)
        write_results(tmp, manifest, merged.cells)
    return {"sweep": str(out), "cells": len(merged.cells), "sources": [str(p) for p in sources],
            "results": str(out / RESULTS)}
