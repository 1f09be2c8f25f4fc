"""The index artefact: frame embeddings, a FAISS index over them, and the per-row tables.

Directory layout (row i of every table is FAISS id i; an episode's frames are contiguous and in
frame order)::

    manifest.json         kind "index": IndexConfig, encoder + dataset identity, files' sha256
    embeddings.npy        float32 (N, E)   one embedding per camera, concatenated in camera order
    index.faiss           faiss.write_index of a flat | hnsw | ivf L2 index over embeddings.npy
    tables/state.npy      float32 (N, D)   joint state, order = manifest["joint_names"]
    tables/next_row.npy   int64   (N,)     row k_ahead later in the same episode (clamped)
    tables/episode.npy    int32   (N,)     episode number in the dataset
    tables/frame.npy      int64   (N,)     frame number within the episode
    tables/dataset_row.npy int64  (N,)     row in the dataset
    tables/timestamp.npy  int64   (N,)     ns, the dataset's tick time
    tables/command.npy    float32 (N, D)   commanded joint target (only where the dataset has one)
    encoder/              a copy of the encoder artefact (manifest.json + backbone.pt)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.artefact_kinds import INDEX
from holodex_cli.artifacts import verify_files
from holodex_cli.errors import InputError, UsageError
from holodex_cli.vinn_core.faiss_index import INDEX_TYPES
from holodex_cli.vinn_core.vinn import OPTIONAL_TABLES, TABLES

EMBEDDINGS = "embeddings.npy"
FAISS_FILE = "index.faiss"
ENCODER_DIR = "encoder"


def table_file(name: str) -> str:
    return f"tables/{name}.npy"


@dataclass
class IndexConfig:
    """What ``build-index`` was asked for, resolved (None fields filled in from the inputs)."""

    cameras: list[str] | None = None  # None: the encoder's cameras (or all the dataset's)
    episodes: list[int] | None = None  # None: every episode
    index_type: str = "auto"  # auto (flat up to 5k frames, ivf above) | flat | hnsw | ivf
    k_ahead: int | None = None  # None: the dataset's skip
    batch_size: int = 64
    device: str = "cpu"
    threads: int | None = None  # torch and FAISS threads while building; None: library default
    hnsw_m: int = 32
    hnsw_ef_construction: int = 40
    hnsw_ef_search: int = 64
    ivf_nlist: int | None = None  # None: one list per 50 frames (faiss_index.auto_nlist)
    ivf_nprobe: int | None = None  # None: faiss_index.auto_nprobe(nlist)

    def validate(self) -> "IndexConfig":
        """The checks that need no inputs (the frame count's come with the dataset)."""
        if self.index_type not in INDEX_TYPES + ("auto",):
            raise UsageError(f"unknown index type {self.index_type!r}; choose one of auto, "
                             f"{', '.join(INDEX_TYPES)}")
        for name in ("batch_size", "hnsw_m", "hnsw_ef_construction", "hnsw_ef_search"):
            if int(getattr(self, name)) < 1:
                raise UsageError(f"`{name}` must be >= 1, got {getattr(self, name)}")
        for name in ("threads", "ivf_nlist", "ivf_nprobe"):
            if getattr(self, name) is not None and int(getattr(self, name)) < 1:
                raise UsageError(f"`{name}` must be >= 1, got {getattr(self, name)}")
        if self.k_ahead is not None and int(self.k_ahead) < 0:
            raise UsageError(f"`k_ahead` must be >= 0, got {self.k_ahead}")
        return self


@dataclass
class IndexArtifact:
    """A loaded index directory (tables memory-mapped)."""

    path: Path
    manifest: dict[str, Any]
    tables: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def config(self) -> IndexConfig:
        return IndexConfig(**self.manifest["config"])

    @property
    def num_rows(self) -> int:
        return int(self.manifest["num_rows"])

    @property
    def joint_names(self) -> list[str]:
        return list(self.manifest["joint_names"])

    def embeddings(self) -> np.ndarray:
        return np.load(self.path / EMBEDDINGS, mmap_mode="r")

    def faiss_index(self):
        from holodex_cli.vinn_core.faiss_index import read_index

        return read_index(self.path / FAISS_FILE)

    @property
    def encoder_dir(self) -> Path:
        return self.path / ENCODER_DIR


def load_index(path: str | Path, *, verify: bool = True) -> IndexArtifact:
    path = Path(path)
    manifest = INDEX.read_manifest(path)
    if verify:
        verify_files(path, manifest.get("files", {}), "index", "rebuild it")
    art = IndexArtifact(path, manifest)
    for name in TABLES + OPTIONAL_TABLES:
        f = path / table_file(name)
        if not f.is_file():
            if name in OPTIONAL_TABLES:
                continue
            raise InputError(f"index is missing {table_file(name)}; rebuild it", path=path)
        art.tables[name] = np.load(f, mmap_mode="r")
        if len(art.tables[name]) != art.num_rows:
            raise InputError(f"{table_file(name)} has {len(art.tables[name])} rows, manifest says "
                             f"{art.num_rows}; rebuild the index", path=path)
    return art
