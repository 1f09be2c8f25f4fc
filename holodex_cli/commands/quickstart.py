"""``holodex quickstart``: ingest -> encoder -> index -> policy -> evaluation -> report on data_samples/."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Optional

import typer

from holodex_cli.commands._config import configurable
from holodex_cli.models.ssl import method_names


def _given(names: list[str]) -> set[str]:
    """The options of the running command set on its command line (or by --config), not defaults."""
    from holodex_cli.commands._flags import get_current_context

    ctx = get_current_context()
    return {n for n in names if getattr(ctx.get_parameter_source(n), "name", "DEFAULT") != "DEFAULT"}


def _kept(out: Path) -> Optional[str]:
    """An interrupted quickstart's line: what OUT holds, what is left, the command to continue."""
    from holodex_cli.commands._interrupts import continue_command, size_text
    from holodex_cli.quickstart import STATE_FILE, finished_stages

    if not (out / STATE_FILE).is_file():
        return None  # removed (nothing was finished), or never made
    stages = finished_stages(out)
    done = ", ".join(stages["done"]) or "only its settings"
    return (f"kept {out}/ ({size_text([out])}: {done}); still to do: {', '.join(stages['left'])}; "
            f"continue with: {continue_command('--resume', drop=('--overwrite',))} "
            f"(or delete {out}/)")


def register(app: typer.Typer) -> None:
    @app.command("quickstart")
    @configurable()
    def quickstart(
        out: Path = typer.Option(Path("holodex-quickstart"), "--out", help="Directory for every artefact of the run."),
        data: Optional[Path] = typer.Option(None, "--data", help="Recordings to use instead of the bundled data_samples/."),
        algo: str = typer.Option("byol", "--algo", help=f"Self-supervised method: {', '.join(method_names())}; or random (the untrained encoder alone: the floor, indexed and exported)."),
        backbone: Optional[str] = typer.Option(None, "--backbone", help="small-spatial (default), small or resnet18/34/50."),
        encoder_steps: Optional[int] = typer.Option(None, "--steps", help="Encoder training steps (default 300)."),
        augment: Optional[str] = typer.Option(None, "--augment", help="Encoder augmentation: vinn (default here: the bundled demos are spin, where the crop helps), holodex (train-encoder's default: no crop) or vinn-shuffle."),
        sim_episodes: Optional[int] = typer.Option(None, "--sim-episodes", help="Closed-loop episodes per policy and object set (default 20; 0: none)."),
        seed: int = typer.Option(0, "--seed", help="Seed for the split, the training and the sim."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out directory."),
        resume: bool = typer.Option(False, "--resume", help="Continue the interrupted quickstart in --out with the settings it was started with (options given must match them). A rerun with the same options continues it too."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Run the whole pipeline on the bundled sample recordings and print where the report is."""
        from holodex_cli.ablation.config import parse_algos
        from holodex_cli.commands import _ui
        from holodex_cli.errors import UsageError, on_interrupt
        from holodex_cli.quickstart import QuickstartConfig, check_resume, run_quickstart, saved_config

        options = {"data": str(data) if data else None, "algo": parse_algos(algo)[0], "seed": seed,
                   "backbone": backbone, "encoder_steps": encoder_steps, "augment": augment,
                   "sim_episodes": sim_episodes}
        saved = None
        if resume:
            if overwrite:
                raise UsageError("`resume` continues --out's quickstart and `overwrite` replaces "
                                 "it: give one of them")
            saved = saved_config(out) if out.is_dir() else None
            if saved is None and out.exists():
                check_resume(out, QuickstartConfig())  # refuses (exit 4) what is not a quickstart
            if saved is None:
                _ui.info(f"--resume: no quickstart in {out} to continue; starting one")
        if saved is not None:  # the saved settings, but for the options given on the command line
            given = _given(list(options))
            cfg = dataclasses.replace(saved, **{k: v for k, v in options.items() if k in given})
        else:
            cfg = QuickstartConfig(**{k: v for k, v in options.items()
                                      if v is not None or k == "data"})
        if not overwrite:
            done = check_resume(out, cfg.validate())  # other settings: one line, before any work
            if done:
                _ui.info(f"continuing the quickstart in {out}: {', '.join(done)} done before")
        with on_interrupt(lambda: _kept(out)):
            s = run_quickstart(out, cfg, overwrite=overwrite, progress=_ui.rich_progress)
        if as_json:
            _ui.print_json(s)
            return
        h = s["headline"]
        lines = [f"quickstart finished in {s['wall_s']:.0f} s "
                 f"({', '.join(f'{k} {v:.1f} s' for k, v in s['timings_s'].items())})",
                 s["verdict"],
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
        one = (h.get("vinn") or {}).get("one_second")
        if one:
            floor = (h.get("random_init") or {}).get("one_second")
            lines.append(
                "  VINN acts on one demo frame, so judge it against a random demo frame (about the "
                "mean action's + 1.0 on this scale), not the mean action; over 1 s its nearest "
                f"frame's error is {one['nearest']:.2f} against a random frame's "
                f"{one['random_pick']:.2f} and the mean action's {one['mean_action']:.2f}"
                + (f" (random-init encoder {floor['nearest']:.2f})" if floor else ""))
        lines += [f"  ({s['sim']['note']})",
                  f"policy bundle: {s['policy']}  (try: holodex act {s['policy']} {s['dataset']})",
                  f"report: {s['report']}"]
        for line in lines:
            _ui.result(line)  # the summary is the result: stdout
