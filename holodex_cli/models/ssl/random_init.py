"""The floor: an untrained encoder, written like a trained one (``train-encoder --algo random``).

Not an SSL method (there is no loss and nothing to optimise): the backbone keeps the seeded
initialisation a trained encoder starts from, so ``--algo random --seed S`` gives exactly the
weights ``--algo byol --seed S`` starts training from, and its held-out action error is the
"untrained encoder" figure beside every trained encoder's validation. Everything else (input
size, preprocessing, cameras, normalisation from the training frames, manifest) is the trained
encoder's, so build-index, export and the runtime take it unchanged.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from holodex_cli.errors import UsageError
from holodex_cli.models.backbones import build_backbone

# TrainConfig fields that only steer optimisation: with nothing to train, a value other than
# the default is refused (one line naming them) rather than silently dropped. The checkpoint
# bookkeeping (`checkpoint_every`, `val_every`, `log_every`) is ignored: there are no steps to
# checkpoint, validate or log between, and the one validation is always taken.
TRAINING_ONLY = ("epochs", "steps", "batch_size", "lr", "optimizer", "weight_decay",
                 "lr_schedule", "warmup_steps", "augment", "pretrained", "resume",
                 "keep_checkpoints", "method_options")


def random_init_backbone(arch: str, seed: int, input_stage: str = "rgb") -> nn.Module:
    """``arch`` initialised from ``seed`` (the global torch RNG is seeded, as training does)."""
    torch.manual_seed(int(seed))
    return build_backbone(arch, input_stage)


def training_only_settings(config: Any) -> list[str]:
    """The training-only fields of ``config`` (a TrainConfig) set away from their defaults."""
    import dataclasses

    defaults = {f.name: (f.default_factory() if f.default_factory is not dataclasses.MISSING
                         else f.default) for f in dataclasses.fields(config)}
    return [name for name in TRAINING_ONLY if getattr(config, name) != defaults[name]]


def check_untrained_request(config: Any) -> None:
    """UsageError naming the training-only settings a ``random`` request sets."""
    bad = training_only_settings(config)
    if bad:
        fields = ", ".join(f"`{b}`" for b in bad)
        raise UsageError(f"`algo` random writes an untrained encoder: nothing is trained, so "
                         f"{fields} cannot apply; drop {'it' if len(bad) == 1 else 'them'}")


def save_untrained(out: Any, backbone: nn.Module, spec: Any, *, seed: int, dataset: Any,
                   episodes: list[int], normalisation: str, command: str | None = None) -> None:
    """An untrained ``backbone`` (built by :func:`random_init_backbone` with ``seed``) and its
    ``spec`` as an encoder directory at ``out`` (atomic), for callers that made them elsewhere
    (the ablation's reference group). ``train-encoder --algo random`` writes its own, with the
    resolved config, curve and validation (``holodex_cli.models.trainer.write_untrained``)."""
    from pathlib import Path

    from holodex_cli.artifacts import atomic_directory, provenance
    from holodex_cli.models.encoder_store import save_encoder
    from holodex_cli.models.train_output import bare_backbone

    with atomic_directory(Path(out), overwrite=Path(out).exists(), inputs=[str(dataset)]) as tmp:
        save_encoder(tmp, bare_backbone(backbone), spec,
                     method={"name": "random", "options": {}, "init_seed": int(seed)},
                     training={"steps": 0, "episodes": list(episodes),
                               "normalisation": normalisation},
                     provenance=provenance(command, inputs={"dataset": str(dataset)}))
