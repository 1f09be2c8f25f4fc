"""``holodex build-index``: embed a dataset's frames with an encoder into a searchable index."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from holodex_cli.commands._config import Saved, configurable, index_list, provenance_inputs

# the index manifest's ``config`` (the resolved IndexConfig) -> build-index's options
SAVED = Saved(
    kind="index", command=("build-index",), section="config",
    fields={"cameras": "camera", "episodes": ("episodes", index_list), "index_type": "index",
            "k_ahead": "k-ahead", "batch_size": "batch-size", "device": "device",
            "threads": "threads"},
    # FAISS parameters only the library sets, at these values from the command line (None: the
    # auto rule by index size); earlier releases always probed 16 IVF lists
    fixed={"hnsw_m": 32, "hnsw_ef_construction": 40, "hnsw_ef_search": 64, "ivf_nlist": None,
           "ivf_nprobe": None},
    superseded={"ivf_nprobe": (16,)},
    inputs=lambda m: provenance_inputs(m, ("dataset", None), ("encoder", "--encoder")))


def register(app: typer.Typer) -> None:
    @app.command("build-index")
    @configurable(SAVED)
    def build_index(
        dataset: Path = typer.Argument(..., help="Dataset directory (from ingest)."),
        encoder: Path = typer.Option(..., "--encoder", help="Encoder directory (from train-encoder)."),
        out: Path = typer.Option(..., "--out", help="Index directory to write."),
        episodes: Optional[str] = typer.Option(None, "--episodes", help="Episodes to index, e.g. 0,2,5-9 (default: all)."),
        camera: Optional[List[str]] = typer.Option(None, "--camera", help="Camera(s) to embed, repeatable; several are concatenated (default: the encoder's)."),
        index: str = typer.Option("auto", "--index", help="FAISS index: auto (flat up to 5k frames, ivf above), flat (exact), hnsw or ivf (approximate, for large databases)."),
        k_ahead: Optional[int] = typer.Option(None, "--k-ahead", help="Steps ahead for the next-row table (default: the dataset's skip)."),
        batch_size: int = typer.Option(64, "--batch-size", help="Frames per encoder batch."),
        device: str = typer.Option("cpu", "--device", help="Torch device for embedding."),
        threads: Optional[int] = typer.Option(None, "--threads", help="Torch/FAISS threads (default: library default)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing index."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Embed every frame of the chosen episodes and store embeddings, a FAISS index and the state tables."""
        from holodex_cli.commands import _ui
        from holodex_cli.commands._episodes import parse_episodes
        from holodex_cli.knn.build import build_index as run
        from holodex_cli.knn.index_store import IndexConfig
        from holodex_cli.words import count

        cfg = IndexConfig(cameras=list(camera) if camera else None, episodes=parse_episodes(episodes),
                          index_type=index, k_ahead=k_ahead, batch_size=batch_size, device=device,
                          threads=threads)
        with _ui.guarded_output(out, [dataset, encoder]):
            summary = run(dataset, encoder, out, cfg, overwrite=overwrite, progress=_ui.rich_progress)
        summary.pop("manifest", None)
        if as_json:
            _ui.print_json(summary)
        else:
            _ui.result(f"wrote {out}: {count(summary['rows'], 'frame')} of "
                       f"{count(summary['episodes'], 'episode')}, "
                     f"{summary['embedding_dim']}-d ({', '.join(summary['cameras'])}), "
                     f"{summary['index_type']} index, {summary['frames_per_second']} frames/s")
