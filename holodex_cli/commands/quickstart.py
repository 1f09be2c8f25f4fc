"""``holodex quickstart``: ingest -> encoder -> index -> policy -> evaluation -> report on data_samples/."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from holodex_cli.commands._config import configurable
from holodex_cli.models.ssl import method_names


def register(app: typer.Typer) -> None:
    @app.command("quickstart")
    @configurable()
    def quickstart(
        out: Path = typer.Option(Path("holodex-quickstart"), "--out", help="Directory for every artefact of the run."),
        data: Optional[Path] = typer.Option(None, "--data", help="Recordings to use instead of the bundled data_samples/."),
        algo: str = typer.Option("byol", "--algo", help=f"Self-supervised method: {', '.join(method_names())}."),
        backbone: Optional[str] = typer.Option(None, "--backbone", help="small-spatial (default), small or resnet18/34/50."),
        steps: Optional[int] = typer.Option(None, "--steps", help="Encoder training steps (default 300)."),
        augment: Optional[str] = typer.Option(None, "--augment", help="Encoder augmentation: vinn (default here: the bundled demos are spin, where the crop helps), holodex (train-encoder's default: no crop) or vinn-shuffle."),
        sim_episodes: Optional[int] = typer.Option(None, "--sim-episodes", help="Closed-loop episodes per policy and object set (default 20; 0: none)."),
        seed: int = typer.Option(0, "--seed", help="Seed for the split, the training and the sim."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out directory."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Run the whole pipeline on the bundled sample recordings and print where the report is."""
        from holodex_cli.ablation.config import parse_algos
        from holodex_cli.commands import _ui
        from holodex_cli.quickstart import QuickstartConfig, run_quickstart

        given = {"backbone": backbone, "encoder_steps": steps, "augment": augment,
                 "sim_episodes": sim_episodes}
        cfg = QuickstartConfig(data=str(data) if data else None, algo=parse_algos(algo)[0],
                               seed=seed, **{k: v for k, v in given.items() if v is not None})
        s = run_quickstart(out, cfg, overwrite=overwrite, progress=_ui.rich_progress)
        if as_json:
            _ui.print_json(s)
            return
        h = s["headline"]
        lines = [f"quickstart finished in {s['wall_s']:.0f} s "
                 f"({', '.join(f'{k} {v:.1f} s' for k, v in s['timings_s'].items())})",
                 f"held-out action MSE with {h['demos']} demos (lower is better):"]
        from holodex_cli.reporting.tables import ALGO_NAMES

        pretty = ALGO_NAMES.get(cfg.algo, cfg.algo)
        names = {"vinn": f"VINN ({pretty})", "bc_rep": f"BC-Rep ({pretty})", "bc": "BC",
                 "random_init": "VINN, random-init encoder", "mean_action": "mean action",
                 "teacher": "scripted teacher", "random_actions": "random actions",
                 "replay": "blind replay of a demo", "state_nn": "joint-state nearest neighbour"}
        for key, name in names.items():
            if key in h:
                e = h[key]
                succ = "".join(f", {o.split('_', 1)[1]} objects {v}" for o, v in e.items()
                               if o.startswith("success_"))
                mse = f"{e['mse']:.3f}" if e["mse"] is not None else "  -  "
                lines.append(f"  {name:<28} {mse}{succ}")
        lines += [f"  ({s['sim']['note']})",
                  f"policy bundle: {s['policy']}  (try: holodex act {s['policy']} {s['dataset']})",
                  f"report: {s['report']}"]
        for line in lines:
            _ui.result(line)  # the summary is the result: stdout
