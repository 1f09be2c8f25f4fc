"""``holodex act``: replay a dataset through a policy bundle; actions for every frame, the
self-retrieval check on indexed frames and the held-out action error on the others."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from holodex_cli.commands._config import configurable


def register(app: typer.Typer) -> None:
    @app.command("act")
    @configurable()
    def act(
        policy: Path = typer.Argument(..., help="Policy bundle directory (from export)."),
        source: Path = typer.Argument(..., help="Dataset directory to replay."),
        episodes: Optional[str] = typer.Option(None, "--episodes", help="Episodes to replay, e.g. 0,2,5-9 (default: all)."),
        out: Optional[Path] = typer.Option(None, "--out", help="Write per-frame actions to a .npz or .csv file."),
        k: Optional[int] = typer.Option(None, "--k", help="Override the bundle's k."),
        weighting: Optional[str] = typer.Option(None, "--weighting", help="Override: softmax, uniform or nearest."),
        temperature: Optional[float] = typer.Option(None, "--temperature", help="Override the softmax temperature."),
        mode: Optional[str] = typer.Option(None, "--mode", help="Override: current or relative."),
        buffer: Optional[int] = typer.Option(None, "--buffer", help="Override the recency buffer size."),
        state_weight: Optional[float] = typer.Option(None, "--state-weight", help="Override λ of the state term."),
        threads: int = typer.Option(1, "--threads", help="Torch/FAISS threads."),
        precision: Optional[str] = typer.Option(None, "--precision", help="Encoder precision: float32 (default) or int8 (bundles exported with --quantize int8)."),
        as_json: bool = typer.Option(False, "--json", help="Print summary and per-frame actions as one JSON document."),
    ) -> None:
        """Compute the action for every frame as a robot would; check self-retrieval on indexed frames and report the held-out action error on the episodes the bundle was not built from."""
        from holodex_cli.commands import _ui
        from holodex_cli.commands._episodes import parse_episodes
        from holodex_cli.errors import UsageError
        from holodex_cli.knn.replay import replay, write_actions

        overrides = {k_: v for k_, v in {"k": k, "weighting": weighting, "temperature": temperature,
                                         "mode": mode, "buffer": buffer, "state_weight": state_weight,
                                         "threads": threads, "precision": precision}.items()
                     if v is not None}
        if out is not None and out.suffix.lower() not in (".npz", ".csv"):
            raise UsageError(f"--out must end in .npz or .csv, got {out.name!r}")
        result = replay(policy, source, parse_episodes(episodes), overrides, progress=_ui.rich_progress)
        summary = result.summary()
        if out is not None:
            write_actions(result, out)
            summary["out"] = str(out)
        if as_json:
            if out is None:
                summary["frames_detail"] = [
                    {"episode": int(result.episode[i]), "frame": int(result.frame[i]),
                     "dataset_row": int(result.dataset_row[i]), "action": result.actions[i].tolist(),
                     "nearest_row": int(result.nearest_row[i]),
                     "nearest_distance": float(result.nearest_distance[i])}
                    for i in range(len(result.frame))]
            _ui.print_json(summary)
        else:
            _ui.result(f"{summary['frames']} frames of episodes {summary['episodes']}"
                       + (f" -> {out}" if out else ""))
            chk = summary["self_retrieval"]
            if chk is None:
                for note in summary["notes"]:
                    _ui.info(note)
            else:
                verdict = "passed" if chk["passed"] else "FAILED"
                _ui.result(f"self-retrieval {verdict}: {chk['self_hits']} self hits, "
                         f"{chk['duplicate_ties']} duplicate ties, {chk['misses']} misses, "
                         f"{chk['action_mismatches']} action mismatches over {chk['frames_checked']} "
                         f"frames; max self distance {chk['max_self_distance']:.3g}")
            held = summary["held_out"]
            if held is not None:
                eps = held["episodes"]
                shown = ", ".join(map(str, eps[:8])) + (", ..." if len(eps) > 8 else "")
                one = held["one_second"]
                towards = "commanded targets" if held["replayed_target"] == "command" else "states"
                _ui.result(f"held-out action error on {held['frames']} frames of episode(s) {shown} "
                           f"(MSE z-scored per joint; lower is better):")
                _ui.result(f"  next step, the report's figure: {held['mse_report_protocol']:.3f} "
                           f"(a random demo frame {held['random_pick_mse']:.3f}, the mean action "
                           f"{held['mean_action_mse']:.3f})")
                _ui.result(f"  over 1 s ({one['frames_ahead']} frames): {one['nearest']:.3f} "
                           f"(a random demo frame {one['random_pick']:.3f}, the mean action "
                           f"{one['mean_action']:.3f})")
                _ui.result(f"  as replayed (mode {held['replayed_mode']}, towards {towards}): "
                           f"{held['mse_as_replayed']:.3f}")
        if summary["self_retrieval"] is not None and not summary["self_retrieval"]["passed"]:
            from holodex_cli.errors import IntegrityError

            raise IntegrityError("self-retrieval check failed: the bundle does not reproduce its own "
                                 "frames (see the figures above)", path=policy)
