"""``build-index``: embed a dataset's frames with an encoder and store them for nearest-neighbour search."""

from __future__ import annotations

import dataclasses
import logging
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli.artefact_kinds import INDEX
from holodex_cli.camera_preprocess import preprocess_dicts
from holodex_cli.artifacts import (MANIFEST, atomic_directory, hash_tree, provenance,
                                   check_new_output, sha256_file)
from holodex_cli.errors import UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.knn import index_store as store
from holodex_cli.knn.index_store import IndexConfig
from holodex_cli.knn.embedding import embed_dataset
from holodex_cli.vinn_core.faiss_index import (make_faiss_index, resolve_index_type, search_params,
                                               write_index)
from holodex_cli.vinn_core.tables import frame_tables
from holodex_cli.models.device import resolve_device
from holodex_cli.models.encoder_store import (WEIGHTS, EncoderSpec, camera_preprocess_from_dataset,
                                              load_encoder)
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.threads import set_threads

log = logging.getLogger(__name__)


def resolve_cameras(requested: list[str] | None, spec: EncoderSpec, dataset: Dataset) -> list[str]:
    """The ``requested`` cameras, else the encoder's training cameras, else every camera of the dataset."""
    if requested:
        cams = list(dict.fromkeys(requested))
        for c in cams:
            dataset.camera(c)  # UsageError naming the dataset's cameras
            if spec.cameras and c not in spec.cameras:
                log.warning("encoder was trained on %s, not %s; embedding %s with it anyway",
                            ", ".join(spec.cameras), c, c)
        return cams
    if spec.cameras:
        missing = [c for c in spec.cameras if c not in dataset.cameras]
        if missing:
            raise UsageError(f"the encoder was trained on camera(s) {', '.join(spec.cameras)} but the "
                             f"dataset has {', '.join(dataset.cameras)}; choose with `camera`",
                             path=dataset.path)
        return list(spec.cameras)
    return dataset.cameras


def build_index(dataset_path: str | Path, encoder_path: str | Path, out: str | Path,
                config: IndexConfig | None = None, *, overwrite: bool = False,
                progress: ProgressFactory = null_progress, command: str | None = None) -> dict[str, Any]:
    """Embed the chosen episodes' frames and write an index directory; returns a summary."""
    cfg = (dataclasses.replace(config) if config is not None else IndexConfig()).validate()
    device = resolve_device(cfg.device)
    check_new_output(out, overwrite, [dataset_path, encoder_path])  # before the work, not only at the end
    dataset = Dataset.open(dataset_path)
    encoder_path = Path(encoder_path)
    backbone, spec, enc_manifest = load_encoder(encoder_path, device)
    weights_sha = enc_manifest["weights_sha256"]  # verified by load_encoder

    cfg.cameras = resolve_cameras(cfg.cameras, spec, dataset)
    episodes = sorted(set(cfg.episodes)) if cfg.episodes is not None else [e.index for e in dataset.episodes]
    rows = dataset.rows(episodes)
    if len(rows) == 0:
        raise UsageError("no frames to index: the chosen episodes are empty", path=dataset.path)
    cfg.episodes = episodes
    cfg.index_type = resolve_index_type(cfg.index_type, len(rows))
    cfg.k_ahead = dataset.skip if cfg.k_ahead is None else int(cfg.k_ahead)
    if cfg.index_type == "ivf" and cfg.ivf_nlist and cfg.ivf_nlist > len(rows):
        raise UsageError(f"`ivf_nlist` {cfg.ivf_nlist} exceeds the {len(rows)} frames to index")
    if cfg.threads:
        set_threads(cfg.threads)

    preprocess = camera_preprocess_from_dataset(dataset, cfg.cameras)
    for cam in cfg.cameras:
        trained = spec.camera_preprocess.get(cam)
        if trained is not None and trained != preprocess[cam]:
            log.warning("camera %s: the encoder's training frames were prepared as %s, the dataset's "
                        "as %s", cam, trained, preprocess[cam])

    t0 = time.perf_counter()
    embeddings = embed_dataset(backbone, spec, dataset, cfg.cameras, rows,
                               batch_size=cfg.batch_size, device=device, progress=progress)
    embed_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    index = make_faiss_index(embeddings, cfg.index_type, hnsw_m=cfg.hnsw_m,
                             hnsw_ef_construction=cfg.hnsw_ef_construction,
                             hnsw_ef_search=cfg.hnsw_ef_search, ivf_nlist=cfg.ivf_nlist,
                             ivf_nprobe=cfg.ivf_nprobe)
    index_s = time.perf_counter() - t1

    tables = frame_tables(dataset, rows, cfg.k_ahead)  # whole episodes are indexed

    frames = len(rows) * len(cfg.cameras)
    with atomic_directory(out, overwrite, inputs=[dataset_path, encoder_path]) as tmp:
        np.save(tmp / store.EMBEDDINGS, embeddings)
        write_index(index, tmp / store.FAISS_FILE)
        (tmp / "tables").mkdir()
        for name, arr in tables.items():
            np.save(tmp / store.table_file(name), arr)
        (tmp / store.ENCODER_DIR).mkdir()
        for name in (MANIFEST, WEIGHTS):
            shutil.copy2(encoder_path / name, tmp / store.ENCODER_DIR / name)
        manifest = INDEX.write_manifest(
            tmp,
            config=dataclasses.asdict(cfg),
            num_rows=len(rows),
            num_episodes=len(episodes),
            embedding_dim=int(embeddings.shape[1]),
            feature_dim=spec.feature_dim,
            cameras=cfg.cameras,
            camera_preprocess=preprocess_dicts(preprocess),
            joint_names=dataset.joint_names,
            hz=dataset.hz,
            skip=dataset.skip,
            index={"type": cfg.index_type, "params": search_params(index)},
            encoder={"path": str(encoder_path.resolve()),
                     "manifest_sha256": sha256_file(encoder_path / MANIFEST),
                     "weights_sha256": weights_sha, "spec": dataclasses.asdict(spec)},
            dataset={"path": str(Path(dataset_path).resolve()),
                     "manifest_sha256": sha256_file(Path(dataset_path) / MANIFEST),
                     "num_frames": dataset.num_frames, "num_episodes": len(dataset.episodes)},
            timing={"embed_seconds": embed_s, "frames_per_second": frames / max(embed_s, 1e-9),
                    "index_seconds": index_s},
            provenance=provenance(command, {"dataset": dataset_path, "encoder": encoder_path}),
            files=hash_tree(tmp),
        )
    log.info("indexed %d frames of %d episodes (%s) at %.1f frames/s", len(rows), len(episodes),
             ", ".join(cfg.cameras), frames / max(embed_s, 1e-9))
    return {"path": str(out), "rows": len(rows), "episodes": len(episodes), "cameras": cfg.cameras,
            "embedding_dim": int(embeddings.shape[1]), "index_type": cfg.index_type,
            "k_ahead": cfg.k_ahead, "embed_seconds": round(embed_s, 3),
            "frames_per_second": round(frames / max(embed_s, 1e-9), 1), "manifest": manifest}

