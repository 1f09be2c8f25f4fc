"""``holodex export``: an index -> a self-contained VINN policy bundle for the runtime."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from holodex_cli.commands._config import Saved, configurable
from holodex_cli.vinn_core.options import VinnOptions as _V  # stdlib only: the defaults


def _index(manifest: dict) -> list[tuple[str, str, None]]:
    path = ((manifest.get("source") or {}).get("index") or {}).get("path")
    return [("index", path, None)] if path else []


# the bundle manifest's ``config`` ({"index", "options": VinnOptions}) -> export's options
SAVED = Saved(
    kind="policy", command=("export",), section="config",
    fields={"options.k": "k", "options.weighting": "weighting", "options.temperature": "temperature",
            "options.mode": "mode", "options.k_ahead": "k-ahead", "options.buffer": "buffer",
            "options.state_weight": "state-weight", "options.candidates": "candidates",
            "options.follow": "follow", "options.min_step": "min-step", "options.target": "target",
            "quantize": "quantize"},
    ignore=frozenset({"index"}),  # the argument
    inputs=_index)


def register(app: typer.Typer) -> None:
    @app.command("export")
    @configurable(SAVED)
    def export(
        index: Path = typer.Argument(..., help="Index directory (from build-index)."),
        out: Path = typer.Option(..., "--out", help="Policy bundle directory to write."),
        k: Optional[int] = typer.Option(None, "--k", help=f"Neighbours per action (default {_V.k}, Holo-Dex)."),
        weighting: Optional[str] = typer.Option(None, "--weighting", help=f"nearest (Holo-Dex), softmax (VINN) or uniform (default {_V.weighting})."),
        temperature: Optional[float] = typer.Option(None, "--temperature", help=f"Softmax temperature T (default {_V.temperature})."),
        mode: Optional[str] = typer.Option(None, "--mode", help=r"current: sum w s\[t*+k] - s_t (default); relative: sum w (s\[t*+k] - s\[t*])."),
        k_ahead: Optional[int] = typer.Option(None, "--k-ahead", help="Steps ahead in the neighbour's episode (default: the index's)."),
        buffer: Optional[int] = typer.Option(None, "--buffer", help=f"Recency buffer: skip the last B neighbours used (default {_V.buffer}; Holo-Dex used 10; 0 = off)."),
        state_weight: Optional[float] = typer.Option(None, "--state-weight", help="λ of the state term λ·|s - s_i| added to the image distance (T-Dex)."),
        candidates: Optional[int] = typer.Option(None, "--candidates", help="Frames fetched before re-ranking with the state term (default max(64, 4(k+B)))."),
        min_step: Optional[float] = typer.Option(None, "--min-step", help=f"Skip demo frames whose demo never moves the hand this far again, and move the target on past pauses until it is this far (L2 over the state, rad for joints; default {_V.min_step}; 0 = off)."),
        follow: Optional[int] = typer.Option(None, "--follow", help=f"Follow the chosen demo for F ticks before the next search (default {_V.follow}: search every tick)."),
        target: Optional[str] = typer.Option(None, "--target", help=rf"What s\[t*+k] is: command (the demo's commanded joint target), state (its measured joint state) or auto (default {_V.target}: command where the dataset recorded a command topic)."),
        quantize: Optional[str] = typer.Option(None, "--quantize", help="int8: also write an int8 encoder (~2x faster on CPU), kept only if it finds the same nearest frame as float for >= 99% of the index's own frames; used when loaded with precision int8."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing bundle."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Write the encoder (torch.export program + state dict), preprocessing, FAISS index, state tables and options."""
        from holodex_cli.commands import _ui
        from holodex_cli.knn.export import export_policy

        options = {"k": k, "weighting": weighting, "temperature": temperature, "mode": mode,
                   "k_ahead": k_ahead, "buffer": buffer, "state_weight": state_weight,
                   "candidates": candidates, "follow": follow, "min_step": min_step, "target": target}
        summary = export_policy(index, out, options, overwrite=overwrite, quantize=quantize,
                                progress=_ui.rich_progress)
        if as_json:
            _ui.print_json(summary)
        else:
            o = summary["options"]
            _ui.result(f"wrote {out}: vinn policy over {summary['rows']} frames ({summary['index_type']}), "
                     f"k={o['k']} {o['weighting']} T={o['temperature']} mode={o['mode']} "
                     f"k_ahead={o['k_ahead']} buffer={o['buffer']} min_step={o['min_step']} "
                     f"state_weight={o['state_weight']} target={summary['target']}, "
                     f"{summary['size_bytes'] / 1e6:.1f} MB")
            if "int8_check" in summary:
                c = summary["int8_check"]
                _ui.result(f"int8 encoder: same nearest frame as float for {c['int8_nearest_agreement']:.1%} "
                           f"of {c['int8_checked_on']} index frames, embeddings within "
                           f"{c['int8_max_rel_error']:.3f} relative error (load with precision int8)")
