"""Does drawing each SSL batch from few demos make the encoder see the task on varied scenes?

On varied scenes every demo has its own lights, textures, object colour and camera pose. In a
batch of frames from many demos the cheapest way to tell two images apart is the scene, so a
contrastive encoder learns the scene, and retrieval then finds a frame of the most alike demo at
any moment of it. With every frame of a batch from G demos, its negatives share a scene and only
what changes within a demo (the hand, the object's pose) tells them apart. This trains the same
method twice, plain batches and batches from G demos, and prints the offline pose retrieval of
both (``bench/retrieval_offline.py``) beside the untrained encoder.

    python bench/scene_batches.py DATASET --task can-spin --out runs/scene_batches \\
        [--algo simclr] [--steps 300] [--groups 2] [--batch-size 64]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def grouped_batches(groups: int):
    """A ``_Run._batch`` whose batch holds batch_size / groups frames of each of ``groups``
    training demos drawn at random (frames with replacement within a demo)."""
    import torch

    def _batch(self, step, perm):
        if not hasattr(self, "_episode_of_sample"):
            ep = np.asarray(self.p.dataset.episode_index)[self.p.train_rows]
            n_cams = self.p.num_samples // len(self.p.train_rows)
            sample_ep = np.tile(ep, n_cams)
            self._episode_of_sample = {e: np.flatnonzero(sample_ep == e) for e in np.unique(ep)}
        rng = np.random.default_rng([self.c.seed, 7, self.ctx.rank, step])
        eps = rng.choice(list(self._episode_of_sample), size=groups, replace=False)
        per = self.c.batch_size // groups
        idx = np.concatenate([rng.choice(self._episode_of_sample[e], size=per) for e in eps])
        batch = self.p.frames.index_select(0, torch.from_numpy(idx).to(self.p.frames.device))
        return batch.to(self.device, non_blocking=True)
    return _batch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--task", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--algo", default="simclr")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--groups", type=int, default=2)
    ap.add_argument("--augment", default="holodex")
    ap.add_argument("--queries", type=int, default=300)
    args = ap.parse_args(argv)

    from holodex_cli.models import trainer
    from holodex_cli.models.train_config import TrainConfig
    import retrieval_offline

    out = Path(args.out)
    encoders = []
    for name, groups in (("plain", None), (f"from-{args.groups}-demos", args.groups)):
        enc = out / f"{args.algo}-{name}"
        encoders.append(str(enc))
        if enc.exists():
            continue
        original = trainer._Run._batch
        if groups:
            trainer._Run._batch = grouped_batches(groups)
        try:
            trainer.train_encoder(TrainConfig(dataset=args.dataset, out=str(enc), algo=args.algo,
                                              steps=args.steps, batch_size=args.batch_size,
                                              augment=args.augment))
        finally:
            trainer._Run._batch = original
    cli = [args.dataset, "--task", args.task, "--queries", str(args.queries),
           "--encoder", "random:small-spatial:64"]
    for enc in encoders:
        cli += ["--encoder", enc]
    return retrieval_offline.main(cli)


if __name__ == "__main__":
    raise SystemExit(main())
