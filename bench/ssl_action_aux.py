"""Does the encoder see the task when it must also predict the demo's own action? (issue 30)

VINN acts with the neighbour's ``s[t*+k] - s[t*]``; BYOL alone learns what makes two crops of a
frame alike, which need not be what decides that action (spin: the post against the handle).
This probe trains the encoder with BYOL plus ``--weight`` times an auxiliary loss: a linear head
on the backbone's features (of the first augmented view, one camera) predicts the row's action
``s[t+k] - s[t]``, z-scored per joint by the training actions' std (no privileged signal: the
demos' joint states are what VINN indexes anyway). ``--no-ssl`` drops BYOL's term (a supervised
encoder for the retrieval). The head is thrown away; the encoder is written like
``train-encoder``'s (score it with ``bench/retrieval_offline.py`` and the plain build-index /
export / sim eval). This script patches the trainer for the probe and changes nothing in the
library.

    python bench/ssl_action_aux.py DATASET --weight 1 --out runs/enc_aux \\
        [--no-ssl] [--input-stage rgb] [--augment vinn] [--epochs 3] [--seed 0] [--compare ENC]

After training it prints how much of the action a ridge regression from the frozen embeddings
(all cameras, the last 6 demos held out) explains (R^2), for the new encoder, every
``--compare`` encoder and the joint state alone: can one frame tell the action at all?
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--out", required=True)
    ap.add_argument("--weight", type=float, default=1.0, help="weight of the action loss")
    ap.add_argument("--no-ssl", action="store_true", help="the action loss alone")
    ap.add_argument("--input-stage", default="rgb")
    ap.add_argument("--augment", default="vinn")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compare", action="append", default=[], help="another encoder for the R^2 line")
    args = ap.parse_args(argv)

    import torch
    from torch import nn

    from holodex_cli.models import trainer
    from holodex_cli.models.train_config import TrainConfig
    from holodex_cli.vinn_core.offline import local_next

    init, byol_forward = trainer._Run.__init__, None
    log: list[tuple[float, float]] = []

    class WithAction(nn.Module):
        """BYOL's loss plus the action head's, on the batch's rows (set by ``_batch``)."""

        def __init__(self, method, head, targets, run):
            super().__init__()
            self.method, self.head, self.run = method, head, run
            self.register_buffer("targets", targets)

        def forward(self, v1, v2):
            rows = self.run._rows
            pred = self.head(self.method.backbone(v1).flatten(1))
            aux = ((pred - self.targets[rows]) ** 2).mean()
            ssl = torch.zeros((), device=v1.device) if args.no_ssl else self.method(v1, v2)
            log.append((float(ssl.detach()), float(aux.detach())))
            return ssl + args.weight * aux

    def patched_init(self, *a, **k):
        init(self, *a, **k)
        p = self.p
        rows = p.train_rows
        st = np.asarray(p.dataset.states, dtype=np.float64)
        nxt = local_next(rows, p.dataset.next_indices())
        act = st[rows][nxt] - st[rows]
        act = (act - act.mean(0)) / np.maximum(act.std(0), 1e-6)
        self._n = len(rows)
        head = nn.Linear(p.spec.feature_dim, act.shape[1]).to(self.device)
        self.model = WithAction(self.method, head, torch.as_tensor(act, dtype=torch.float32), self)
        self.optimizer.add_param_group({"params": list(head.parameters())})

    batch = trainer._Run._batch

    def patched_batch(self, step, perm):
        b = self.c.batch_size
        j = step % self.p.steps_per_epoch
        idx = perm[j * b:(j + 1) * b]
        self._rows = (idx % self._n).to(self.device)
        return batch(self, step, perm)

    trainer._Run.__init__, trainer._Run._batch = patched_init, patched_batch
    cfg = TrainConfig(dataset=args.dataset, out=args.out, algo="byol", input_stage=args.input_stage,
                      augment=args.augment, epochs=args.epochs, seed=args.seed, overwrite=True)
    result = trainer.train_encoder(cfg)
    first, last = np.mean(log[:20], axis=0), np.mean(log[-20:], axis=0)
    print(f"weight {args.weight} no_ssl={args.no_ssl}: {result.steps} steps -> {args.out}; "
          f"BYOL loss {first[0]:.3f} -> {last[0]:.3f}, action loss {first[1]:.3f} -> {last[1]:.3f}")
    linear_r2(args.dataset, [args.out, *args.compare])
    return 0


def linear_r2(dataset: str, encoders: list[str], held_out: int = 6, ridge: float = 1000.0) -> None:
    """Held-out R^2 of a ridge map from frozen embeddings (z-scored) to the z-scored action."""
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.knn.embedding import embed_dataset
    from holodex_cli.models.encoder_store import load_encoder

    ds = Dataset.open(dataset)
    rows = ds.rows()
    st = np.asarray(ds.states, dtype=np.float64)
    act = st[np.asarray(ds.next_indices())[rows]] - st[rows]
    ep = np.asarray(ds.episode_index)[rows]
    test = ep >= np.unique(ep)[-held_out]
    y = (act - act[~test].mean(0)) / (act[~test].std(0) + 1e-6)

    def r2(x: np.ndarray, lam: float) -> float:
        x = (x - x[~test].mean(0)) / (x[~test].std(0) + 1e-6)
        a = x[~test]
        w = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ y[~test])
        return float(1 - ((x[test] @ w - y[test]) ** 2).mean())

    for path in encoders:
        backbone, spec, _ = load_encoder(path)
        x = embed_dataset(backbone, spec, ds, list(spec.cameras), rows).astype(np.float64)
        print(f"  {path}: held-out R^2 of the action from the embedding (ridge {ridge:g}) {r2(x, ridge):.3f}")
    print(f"  joint state: held-out R^2 (least squares) {r2(st[rows], 1e-6):.3f}")


if __name__ == "__main__":
    raise SystemExit(main())
