"""Does BYOL learn the task's state when its two views come from different frames? (issue 30)

BYOL's second view is normally a second augmentation of the same image. Here it can be a
partner frame instead: ``time`` (the same camera up to W rows away in the same demo), ``camera``
(the same row seen by another camera: what both cameras share is the hand and the object, not
each camera's background), ``state`` (the same camera in another demo, among the W nearest rows
by joint state: scene variation between demos as the positive pair) or ``timecam`` (half each).
``same`` is BYOL as ``train-encoder`` runs it. The encoder is written like ``train-encoder``'s
(score it with ``bench/retrieval_offline.py`` and the plain build-index / export / sim eval);
this script patches the trainer's batch for the probe and changes nothing in the library.

    python bench/ssl_positives.py DATASET --mode camera --out runs/enc_camera \\
        [--window 2] [--input-stage gray] [--augment vinn] [--epochs 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

MODES = ("same", "time", "camera", "state", "timecam")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--mode", choices=MODES, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--window", type=int, default=2, help="time: rows either side; state: nearest rows")
    ap.add_argument("--input-stage", default="gray")
    ap.add_argument("--augment", default="vinn")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import torch

    from holodex_cli.models import trainer
    from holodex_cli.models.train_config import TrainConfig

    init = trainer._Run.__init__
    rng = np.random.default_rng(args.seed)

    def patched_init(self, *a, **k):
        init(self, *a, **k)
        rows = self.p.train_rows
        self._n, self._cams = len(rows), len(self.p.config.cameras)
        self._ep = np.asarray(self.p.dataset.episode_index)[rows].astype(np.int64)
        if args.mode == "state":
            st = np.asarray(self.p.dataset.states)[rows].astype(np.float32)
            d = ((st[:, None, :] - st[None, :, :]) ** 2).sum(-1)
            d[self._ep[:, None] == self._ep[None, :]] = np.inf
            self._nn = np.argsort(d, axis=1)[:, :max(1, args.window)]

    def partner(self, idx: torch.Tensor) -> torch.Tensor:
        idx = idx.cpu().numpy()
        c, r = idx // self._n, idx % self._n
        c2, r2 = c, r
        if args.mode in ("time", "timecam"):
            step = rng.integers(-args.window, args.window + 1, size=len(r))
            r2 = np.clip(r + step, 0, self._n - 1)
            r2 = np.where(self._ep[r2] == self._ep[r], r2, r)
        if args.mode == "camera" and self._cams > 1:
            c2 = (c + rng.integers(1, self._cams, size=len(c))) % self._cams
        if args.mode == "timecam" and self._cams > 1:
            c2 = np.where(rng.random(len(c)) < 0.5, (c + 1) % self._cams, c)
        if args.mode == "state":
            r2 = self._nn[r, rng.integers(0, self._nn.shape[1], size=len(r))]
        return torch.from_numpy(c2 * self._n + r2)

    def batch(self, step, perm):
        b = self.c.batch_size
        j = step % self.p.steps_per_epoch
        idx = perm[j * b:(j + 1) * b]
        self._partners = self.p.frames.index_select(0, partner(self, idx))
        return self.p.frames.index_select(0, idx)

    def views(self, batch, step):
        gen = torch.Generator().manual_seed(trainer._seed(self.c.seed, 1, 0, step))
        v1, v2 = self.augment(batch, gen), self.augment(self._partners, gen)
        return (v1.contiguous(memory_format=torch.channels_last),
                v2.contiguous(memory_format=torch.channels_last))

    trainer._Run.__init__, trainer._Run._batch, trainer._Run._views = patched_init, batch, views
    cfg = TrainConfig(dataset=args.dataset, out=args.out, algo="byol", input_stage=args.input_stage,
                      augment=args.augment, epochs=args.epochs, seed=args.seed, overwrite=True)
    result = trainer.train_encoder(cfg)
    print(f"{args.mode}: {result.steps} steps -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
