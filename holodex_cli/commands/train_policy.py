"""``holodex train-policy``: LeRobot's ACT or Diffusion Policy on a holodex dataset (the peers), or
holodex's own BC / BC-Rep baselines, each to be scored beside VINN."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def _kept(directory: Path) -> Optional[str]:
    """An interrupted run's line: the checkpoint left in OUT.ckpt/ and how to continue from it."""
    import contextlib
    import shutil

    from holodex_cli.commands._interrupts import continue_command
    from holodex_cli.models.checkpoint import list_checkpoints

    found = list_checkpoints(directory)
    if not found:
        with contextlib.suppress(OSError):
            shutil.rmtree(directory)  # the export made for a first checkpoint that was not written
        return None
    step = int(found[-1].stem.split("_")[1])
    return (f"kept checkpoints in {directory}/ (the newest at step {step}); continue with: {continue_command('--resume')} (or delete {directory}/)")


def register(app: typer.Typer) -> None:
    @app.command("train-policy")
    def train_policy(
        dataset: Path = typer.Argument(..., help="Dataset directory (from ingest)."),
        policy: str = typer.Option(..., "--policy", help="act (LeRobot's ACT) or diffusion (LeRobot's Diffusion Policy), both needing the lerobot extra; or holodex's baselines bc (end to end) and bc-rep (a head on a frozen --encoder)."),
        out: Path = typer.Option(..., "--out", help="Folder to write: for act / diffusion LeRobot's pretrained-model files (config.json, model.safetensors, processors) and holodex.json; for bc / bc-rep a policy bundle."),
        encoder: Optional[Path] = typer.Option(None, "--encoder", help="bc-rep: the trained encoder (train-encoder) whose frozen features the head reads."),
        episodes: Optional[str] = typer.Option(None, "--episodes", help="Episodes to train on, e.g. 0-7,9 (default: all)."),
        model: str = typer.Option("small", "--model", help="small (default: CPU-sized networks) or lerobot (LeRobot's sizes: ACT width 512, 4 encoder layers; Diffusion U-Net 512-1024-2048)."),
        steps: Optional[int] = typer.Option(None, "--steps", help="Optimiser steps (default: act / diffusion 2000, bc / bc-rep 300; LeRobot's examples: 100k for ACT, 200k for Diffusion Policy, on a GPU)."),
        batch_size: Optional[int] = typer.Option(None, "--batch-size", help="Frames per step (default: act / diffusion 8, bc / bc-rep 32)."),
        lr: Optional[float] = typer.Option(None, "--lr", help="Learning rate (default: act / diffusion 1e-4, LeRobot's ACT uses 1e-5 over 100k steps; bc / bc-rep 3e-4)."),
        image_size: Optional[int] = typer.Option(None, "--image-size", help="Square image size the policy sees (default: act / diffusion the stored size, at most 96; bc 96; bc-rep the encoder's)."),
        use_state: bool = typer.Option(False, "--use-state", help="bc / bc-rep: also feed the joint state to the head."),
        action: str = typer.Option("auto", "--action", help="What the policy predicts, as absolute joint targets: command (the commanded target of the next frame), next (the next frame's measured state) or auto (default: command where the dataset has a command topic)."),
        chunk_size: int = typer.Option(20, "--chunk-size", help="ACT: actions predicted per inference (default 20 = 4 s at 5 Hz; LeRobot's 100)."),
        n_action_steps: Optional[int] = typer.Option(None, "--action-steps", help="Actions run before the next inference (default: ACT 5, diffusion 8)."),
        horizon: int = typer.Option(16, "--horizon", help="Diffusion: actions denoised per inference (a multiple of 4)."),
        n_obs_steps: int = typer.Option(2, "--obs-steps", help="Diffusion: observations it conditions on."),
        inference_steps: int = typer.Option(10, "--inference-steps", help="Diffusion: DDIM denoising steps per inference (LeRobot: DDPM, 100)."),
        device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or mps."),
        seed: int = typer.Option(0, "--seed", help="Random seed."),
        checkpoint_every: Optional[int] = typer.Option(None, "--checkpoint-every", help="Steps between checkpoints in OUT.ckpt/ (default: act / diffusion 500, bc / bc-rep 100; 0: none)."),
        keep_checkpoints: bool = typer.Option(False, "--keep-checkpoints", help="Keep OUT.ckpt/ (and its LeRobot export) after success."),
        resume: bool = typer.Option(False, "--resume", help="Continue from the newest checkpoint in OUT.ckpt/."),
        tensorboard: bool = typer.Option(False, "--tensorboard", help="act / diffusion: the loss curve as TensorBoard events, live in OUT.ckpt/tensorboard/, kept as OUT/tensorboard/ (the logs extra)."),
        threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for torch."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing folder."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Train LeRobot's ACT or Diffusion Policy, or BC / BC-Rep, on a dataset, to score beside VINN (`holodex sim eval OUT`)."""
        import sys

        from holodex_cli.commands import _ui
        from holodex_cli.errors import on_interrupt
        from holodex_cli.io.dataset import parse_index_list
        from holodex_cli.models.checkpoint import checkpoint_dir

        chosen = parse_index_list(episodes)
        if policy in ("bc", "bc-rep") and tensorboard:
            from holodex_cli.errors import UsageError

            raise UsageError("--tensorboard is for act / diffusion (bc and bc-rep train in minutes; "
                             "their loss curve is in the bundle's manifest)")
        if policy in ("bc", "bc-rep"):
            from holodex_cli.peers.baselines import BaselineConfig, train_baseline

            bc = {k: v for k, v in {"steps": steps, "batch_size": batch_size, "lr": lr, "seed": seed,
                                     "use_state": use_state, "image_size": image_size}.items()
                  if v is not None}
            if device != "auto":
                bc["device"] = device
            base = BaselineConfig(dataset=str(dataset), out=str(out), policy=policy,
                                  encoder=str(encoder) if encoder else None, episodes=chosen, bc=bc,
                                  checkpoint_every=100 if checkpoint_every is None else checkpoint_every,
                                  keep_checkpoints=keep_checkpoints,
                                  resume=resume, overwrite=overwrite).validate()
            with _ui.guarded_output(out, [dataset, encoder], extra={checkpoint_dir(out): "--out's checkpoint directory"}), \
                    on_interrupt(lambda: _kept(checkpoint_dir(out))):
                summary = train_baseline(base, progress=_ui.rich_progress, command=" ".join(sys.argv))
            if as_json:
                _ui.print_json(summary)
                return
            _ui.result(f"trained {policy} for {summary['steps']} steps on {summary['frames']} frames of "
                       f"{summary['episodes']} episodes in {summary['train_seconds']:.0f} s, final loss "
                       f"{summary['final_loss']:.4f} -> {summary['out']} (score it: holodex sim eval {summary['out']})")
            return
        from holodex_cli.errors import UsageError
        from holodex_cli.peers.config import PeerConfig

        if encoder is not None or use_state:
            raise UsageError(f"--encoder and --use-state are for bc / bc-rep, not {policy}")
        cfg = PeerConfig(dataset=str(dataset), out=str(out), policy=policy, model=model,
                         steps=2000 if steps is None else steps, batch_size=8 if batch_size is None else batch_size,
                         lr=lr, image_size=image_size, action=action, episodes=chosen,
                         chunk_size=chunk_size, n_action_steps=n_action_steps, horizon=horizon,
                         n_obs_steps=n_obs_steps, inference_steps=inference_steps, device=device,
                         seed=seed, checkpoint_every=500 if checkpoint_every is None else checkpoint_every,
                         keep_checkpoints=keep_checkpoints, resume=resume, num_threads=threads,
                         tensorboard=tensorboard, overwrite=overwrite).validate()
        from holodex_cli.peers.train import import_lerobot_policies, train_peer

        import_lerobot_policies()  # the missing extra is one line, before any work
        with _ui.guarded_output(out, [dataset], extra={checkpoint_dir(out): "--out's checkpoint directory"}), \
                on_interrupt(lambda: _kept(checkpoint_dir(out))):
            result = train_peer(cfg, progress=_ui.rich_progress, command=" ".join(sys.argv))
        summary = {"out": str(result.out), "policy": cfg.policy, "model": cfg.model,
                   "steps": result.steps, "final_loss": result.final_loss,
                   "train_seconds": result.train_seconds, "parameters": result.parameters,
                   "image_size": result.config.image_size, "action": result.config.action,
                   "device": result.config.device}
        if as_json:
            _ui.print_json(summary)
            return
        _ui.result(f"trained {cfg.policy} ({cfg.model}, {result.parameters / 1e6:.1f}M parameters) for "
                   f"{result.steps} steps in {result.train_seconds:.0f} s, final loss "
                   f"{result.final_loss:.4f} -> {result.out} (score it: holodex sim eval {result.out})")
