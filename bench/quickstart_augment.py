"""The quickstart's encoder recipe with each augmentation preset, scored by VINN in closed loop.

Why ``holodex quickstart`` trains its encoder with ``augment="vinn"`` (the random resized crop)
while ``train-encoder``'s default is ``holodex`` (no crop): the quickstart's bundled demos are
spin, where the crop lifts VINN. For each preset and training seed this trains the encoder
exactly as the quickstart's sweep does (``QuickstartConfig``: backbone, image size, steps, batch
size, head width; on every episode of DATASET), then scores all the encoders of a preset
together with ``bench/vinn_closed_loop.py`` (one line per encoder and eval seed, then the sum).

Use development demos and seeds, never the report ones (docs/results.md): e.g. demos recorded
like ``data_samples/regenerate.sh`` but with ``--seed 5150``, eval seeds 2000 and 3000.

    python bench/quickstart_augment.py DATASET --task spin --workdir W \
        [--augment holodex --augment vinn] [--train-seed 0 --train-seed 1 --train-seed 2] \
        [--episodes 50] [--seed 2000 --seed 3000] [--objects train]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def train(dataset: Path, augment: str, seed: int, out: Path) -> None:
    """One encoder of the quickstart's recipe with ``augment``, on every episode of ``dataset``."""
    from holodex_cli.ablation.adapters import train_encoder
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.quickstart import QuickstartConfig

    ds = Dataset.open(dataset)
    cameras = list(ds.cameras)
    cfg = QuickstartConfig(augment=augment).sweep_config(cameras).validate()
    train_encoder(dataset, cfg.algos[0], seed, [e.index for e in ds.episodes], cameras, cfg, out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--task", required=True)
    ap.add_argument("--workdir", type=Path, required=True, help="encoders go here (kept: a rerun reuses them)")
    ap.add_argument("--augment", action="append", default=None, help="preset (repeatable; default holodex and vinn)")
    ap.add_argument("--train-seed", type=int, action="append", default=None, help="default 0, 1, 2")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, action="append", default=None, help="eval seed (default 2000)")
    ap.add_argument("--objects", default="train")
    args = ap.parse_args(argv)

    import vinn_closed_loop

    for augment in args.augment or ["holodex", "vinn"]:
        encoders = []
        for seed in args.train_seed or [0, 1, 2]:
            out = args.workdir / f"enc_{augment}_s{seed}"
            if not (out / "manifest.json").is_file():
                train(args.dataset, augment, seed, out)
            encoders += ["--encoder", str(out)]
        print(f"# augment {augment}", flush=True)
        seeds = [w for s in args.seed or [2000] for w in ("--seed", str(s))]
        vinn_closed_loop.main([str(args.dataset), "--task", args.task, "--episodes", str(args.episodes),
                               "--objects", args.objects, *seeds, *encoders, "--rule", "k=1"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
