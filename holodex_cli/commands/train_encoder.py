"""``holodex train-encoder``: self-supervised image encoder (BYOL, SimCLR, VICReg, MoCo v3)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from holodex_cli.commands._config import Saved, configurable, index_list, pairs, provenance_inputs
from holodex_cli.models.ssl import method_names

_ALGOS = ", ".join(method_names()[:-1]) + " or " + method_names()[-1]  # byol, ... or mocov3


def _steps(value, cfg: dict):
    """A resolved config holds both epochs and the steps they came to: the epochs decide."""
    return None if cfg.get("epochs") is not None else value


# the encoder manifest's ``config`` (the resolved TrainConfig) -> train-encoder's options
SAVED = Saved(
    kind="encoder", command=("train-encoder",), section="config",
    fields={"algo": "algo", "cameras": "camera", "backbone": "backbone", "pretrained": "pretrained",
            "image_size": "image-size", "input_stage": "input-stage", "epochs": "epochs", "steps": ("steps", _steps),
            "batch_size": "batch-size", "lr": "lr", "optimizer": "optimizer",
            "weight_decay": "weight-decay", "lr_schedule": "schedule", "augment": "augment",
            "device": "device", "precision": "precision", "channels_last": "channels-last",
            "episodes": ("episodes", index_list), "val_episodes": ("val-episodes", index_list),
            "val_every": "val-every", "checkpoint_every": "checkpoint-every",
            "keep_checkpoints": "keep-checkpoints", "tensorboard": "tensorboard", "seed": "seed",
            "num_threads": "threads",
            "method_options": ("opt", pairs)},
    # dataset: the argument; out, resume, overwrite: this run's output; warmup_steps: resolved
    # (from the command line always 5% of the steps)
    ignore=frozenset({"dataset", "out", "resume", "overwrite", "warmup_steps"}),
    # settings only the library sets, at these values from the command line
    fixed={"val_k": 5, "val_k_max": 10, "val_weighting": "softmax",
           "val_temperature": 1.0, "val_mode": "current", "log_every": 10},
    inputs=lambda m: provenance_inputs(m, ("dataset", None), ("pretrained", "--pretrained")),
    rerun_options=("--checkpoint-every", "0"),  # nothing beside --out (OUT.ckpt/)
    # measured: a CPU run with its seed gives the same weights again (README "Config files and
    # rerun"); GPU kernels (cuDNN, atomics) are not bit-reproducible
    deterministic=lambda m: (m.get("config") or {}).get("device") == "cpu")


def _method_options(pairs: list[str]) -> dict:
    from holodex_cli.errors import UsageError

    out: dict = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"--opt {pair!r}: expected KEY=VALUE, e.g. --opt proj_hidden_dim=1024")
        for cast in (int, float):
            try:
                out[key] = cast(value)
                break
            except ValueError:
                continue
        else:
            out[key] = value
    return out


def _kept_checkpoints(directory: Path) -> Optional[str]:
    """An interrupted training's line: the checkpoints left in OUT.ckpt/ and the --resume command
    that continues from the newest (None: no checkpoint was written yet, nothing is left)."""
    import contextlib

    from holodex_cli.commands._interrupts import continue_command, size_text
    from holodex_cli.models.checkpoint import list_checkpoints

    found = list_checkpoints(directory)
    if not found:
        with contextlib.suppress(OSError):
            directory.rmdir()  # created for a first checkpoint that was not written
        return None
    step = int(found[-1].stem.split("_")[1])
    n = f"{len(found)} checkpoint{'s' if len(found) > 1 else ''}"
    return (f"kept {n} in {directory}/ ({size_text(found)}, the newest at step {step}: model, "
            f"heads and optimiser state); continue from it with: {continue_command('--resume')} "
            f"(or delete {directory}/)")


def register(app: typer.Typer) -> None:
    @app.command("train-encoder")
    @configurable(SAVED)
    def train_encoder(
        dataset: Path = typer.Argument(..., help="Dataset directory (from ingest)."),
        algo: str = typer.Option("byol", "--algo", help=f"{_ALGOS}; or random: the untrained encoder (seeded by --seed, same architecture and preprocessing), the floor SSL must beat, written in seconds (training options are refused)."),
        out: Path = typer.Option(..., "--out", help="Encoder directory to write."),
        camera: Optional[List[str]] = typer.Option(None, "--camera", help="Camera(s) to train on, repeatable; every camera's frames are samples (default: all)."),
        backbone: str = typer.Option("small-spatial", "--backbone", help="small-spatial (default: a small CNN pooled to a 2x2 grid, CPU-sized), small (globally pooled), resnet18, resnet34 or resnet50."),
        pretrained: Optional[Path] = typer.Option(None, "--pretrained", help="Local torchvision-format weights to start from (nothing is downloaded)."),
        image_size: int = typer.Option(64, "--image-size", help="Square model input, pixels (frames are resized once)."),
        input_stage: str = typer.Option("rgb", "--input-stage", help="What the network does to each image first: rgb (default: nothing), standardize (each image's own mean and spread taken out of every channel), or gray (a luma mix, standardised the same way): takes out what a change of light does to the whole frame. Saved in the encoder and the bundle; every runtime applies it."),
        epochs: Optional[int] = typer.Option(None, "--epochs", help="Passes over the training frames (default 3, CPU-sized; the paper trained for hundreds on a GPU)."),
        steps: Optional[int] = typer.Option(None, "--steps", help="Optimiser steps instead of --epochs."),
        batch_size: int = typer.Option(32, "--batch-size", help="Images per step and process."),
        lr: Optional[float] = typer.Option(None, "--lr", help="Learning rate (default: adam 3e-4; sgd 0.05, lars 0.2 per 256 images)."),
        optimizer: str = typer.Option("adam", "--optimizer", help="adam, sgd or lars."),
        weight_decay: Optional[float] = typer.Option(None, "--weight-decay", help="Weight decay (default: adam 0, sgd 1e-4, lars 1.5e-6)."),
        schedule: str = typer.Option("cosine", "--schedule", help="LR schedule after warm-up: cosine or constant."),
        augment: str = typer.Option("holodex", "--augment", help="holodex (default: colour jitter, grayscale and blur, no crop), vinn (adds a random resized crop: better where the object moves about and its direction decides the action, e.g. spin), or vinn-shuffle (vinn plus colour channels permuted with p 0.5)."),
        device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or mps."),
        precision: str = typer.Option("auto", "--precision", help="auto, fp32, bf16 or fp16 (fp16: GPU only)."),
        channels_last: bool = typer.Option(True, "--channels-last/--no-channels-last", help="channels_last memory format."),
        episodes: Optional[str] = typer.Option(None, "--episodes", help="Training episodes, e.g. 0-7,9 (default: all but --val-episodes)."),
        val_episodes: Optional[str] = typer.Option(None, "--val-episodes", help="Held-out episodes for validation, or 'none' (default: the rest, or the last 20%)."),
        val_every: int = typer.Option(1, "--val-every", help="Epochs between validations (0: only at the end)."),
        checkpoint_every: int = typer.Option(500, "--checkpoint-every", help="Steps between checkpoints in OUT.ckpt/ (0: none)."),
        keep_checkpoints: bool = typer.Option(False, "--keep-checkpoints", help="Keep OUT.ckpt/ after success."),
        resume: bool = typer.Option(False, "--resume", help="Continue from the newest checkpoint in OUT.ckpt/."),
        tensorboard: bool = typer.Option(False, "--tensorboard", help="TensorBoard event files: live in OUT.ckpt/tensorboard/ (tensorboard --logdir OUT.ckpt/tensorboard), then kept as OUT/tensorboard/ (needs the logs extra)."),
        seed: int = typer.Option(0, "--seed", help="Random seed."),
        threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for torch/FAISS (default: cores / processes)."),
        opt: Optional[List[str]] = typer.Option(None, "--opt", help="Method option KEY=VALUE, repeatable (e.g. proj_hidden_dim=1024, tau_base=0.97, temperature=0.1)."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing encoder."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Train a self-supervised encoder on the training episodes' frames."""
        import sys

        from holodex_cli.commands import _ui
        from holodex_cli.errors import on_interrupt
        from holodex_cli.models.checkpoint import checkpoint_dir
        from holodex_cli.models.train_config import TrainConfig, parse_index_list
        from holodex_cli.models.trainer import train_encoder as run

        cfg = TrainConfig(
            dataset=str(dataset), out=str(out), algo=algo, cameras=list(camera or []),
            backbone=backbone, pretrained=str(pretrained) if pretrained else None,
            image_size=image_size, input_stage=input_stage, epochs=epochs, steps=steps, batch_size=batch_size, lr=lr,
            optimizer=optimizer, weight_decay=weight_decay, lr_schedule=schedule, augment=augment,
            device=device, precision=precision, channels_last=channels_last,
            episodes=parse_index_list(episodes), val_episodes=parse_index_list(val_episodes, "--val-episodes"),
            val_every=val_every, checkpoint_every=checkpoint_every,
            keep_checkpoints=keep_checkpoints, tensorboard=tensorboard, resume=resume, seed=seed,
            num_threads=threads,
            method_options=_method_options(list(opt or [])), overwrite=overwrite)
        with _ui.guarded_output(out, [dataset, pretrained], rank_zero_only=True,
                                extra={checkpoint_dir(out): "--out's checkpoint directory"}), \
                on_interrupt(lambda: _kept_checkpoints(checkpoint_dir(out))):
            result = run(cfg, progress=_ui.rich_progress, command=" ".join(sys.argv))
        if result.out is None:  # a non-zero torchrun rank: rank 0 reports
            return
        last = (result.validation or {}).get("last")
        summary = {"out": str(result.out), "algo": cfg.algo, "backbone": cfg.backbone,
                   "steps": result.steps, "final_loss": result.final_loss,
                   "images_per_s": result.images_per_s, "device": result.config.device,
                   "precision": result.config.precision, "validation": result.validation}
        if as_json:
            _ui.print_json(summary)
        else:
            val = ""
            if last:
                val = (f"; held-out action MSE (z-scored, as in the report) at k={last['k']}: "
                       f"{last['mse_at_k']:.3f}; untrained encoder {last['baseline_mse_at_k']:.3f}, "
                       f"mean-action predictor {last['mean_action_mse']:.3f}")
            if result.final_loss is None:  # --algo random: nothing was trained
                val = (f"; held-out action MSE (z-scored, as in the report) at k={last['k']}: "
                       f"{last['mse_at_k']:.3f}, mean-action predictor "
                       f"{last['mean_action_mse']:.3f}") if last else ""
                _ui.result(f"wrote {result.out}: untrained {cfg.backbone} (random init, seed "
                           f"{cfg.seed}, no training){val}")
                return
            _ui.result(f"wrote {result.out}: {cfg.algo} {cfg.backbone}, {result.steps} steps, "
                     f"loss {result.final_loss:.4f}, {result.images_per_s:.0f} images/s on "
                     f"{result.config.device}/{result.config.precision}{val}")
