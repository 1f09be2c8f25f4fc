"""Images/s of BYOL + ResNet-18 training: holodex's data path against a conventional one.

    /work/venv/bin/python bench/bench_train.py [--sizes 96 128] [--steps 8] [--batch-size 32]

* **holodex**: ``holodex_cli.models.trainer.train_encoder`` as the CLI runs it -- frames
  resized once into a uint8 tensor, batches by index, per-sample augmentation batched on
  tensors -- in fp32 and in bf16 autocast + channels_last (the CPU default where the CPU has
  bf16 support).
* **reference**: a per-sample pipeline in the style of lightly's examples: a map-style dataset
  that turns each memory-mapped frame into a PIL image and runs torchvision transforms on it
  (resize, colour jitter p=0.2, grayscale p=0.2, blur p=0.2, to-tensor, normalise) twice, a
  DataLoader batching it, feeding the *same* BYOL model and optimiser in fp32. For a fair
  reading it is also run with bf16 autocast + channels_last, so that the gain of the data path
  and the gain of the precision can be told apart.

Every figure is the median over timed steps (after warm-up) of images per second, one image
being one sample with its two views; with ``--repeats`` the best of the interleaved rounds.
On shared cores prefer ``--threads 1``: a second OpenMP thread that gets descheduled makes
every op wait at a barrier, and the figures become noise. With CUDA available it also reports holodex at 128 px, bf16,
channels_last, and the share of step time spent outside the model (indexing + augmentation).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from holodex_cli.io.dataset import Dataset  # noqa: E402
from holodex_cli.models.augment import BatchAugment, blur_kernel_size  # noqa: E402
from holodex_cli.models.backbones import build_backbone  # noqa: E402
from holodex_cli.models.frames import channel_stats, load_frames  # noqa: E402
from holodex_cli.models.ssl import build_method  # noqa: E402
from holodex_cli.models.train_config import TrainConfig  # noqa: E402
from holodex_cli.models.trainer import train_encoder  # noqa: E402


class PerSampleFrames(torch.utils.data.Dataset):
    """The conventional path: one frame at a time through PIL and torchvision transforms."""

    def __init__(self, path: str, camera: str, size: int, mean, std):
        self.ds = Dataset.open(path)
        self.camera = camera
        self.transform = _reference_transform(size, mean, std)

    def __len__(self) -> int:
        return self.ds.num_frames

    def __getitem__(self, i: int):
        from PIL import Image

        img = Image.fromarray(np.asarray(self.ds.images(self.camera)[i]))
        return self.transform(img), self.transform(img)


def _reference_transform(size: int, mean, std):
    import torchvision.transforms as T

    return T.Compose([
        T.Resize((size, size), antialias=True),
        T.RandomApply([T.ColorJitter(0.8, 0.8, 0.8, 0.2)], p=0.2),
        T.RandomGrayscale(p=0.2),
        T.RandomApply([T.GaussianBlur(blur_kernel_size(size), (0.1, 2.0))], p=0.2),
        T.ToTensor(),
        T.Normalize(mean, std),
    ])


def reference_rate(dataset: str, size: int, batch: int, steps: int, warmup: int, workers: int,
                   bf16_cl: bool, mean, std) -> float:
    torch.manual_seed(0)
    method = build_method("byol", build_backbone("resnet18"))
    if bf16_cl:
        method = method.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam([p for p in method.parameters() if p.requires_grad], lr=3e-4)
    loader = torch.utils.data.DataLoader(
        PerSampleFrames(dataset, "cam_1", size, mean, std), batch_size=batch, shuffle=True,
        drop_last=True, num_workers=workers, persistent_workers=workers > 0,
        multiprocessing_context="spawn" if workers > 0 else None)
    rates, it, step = [], iter(loader), 0
    t = time.perf_counter()
    while step < warmup + steps:
        try:
            v1, v2 = next(it)
        except StopIteration:
            it = iter(loader)
            continue
        if bf16_cl:
            v1 = v1.contiguous(memory_format=torch.channels_last)
            v2 = v2.contiguous(memory_format=torch.channels_last)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16_cl):
            loss = method(v1, v2)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        method.on_step_end(step, warmup + steps)
        now = time.perf_counter()
        if step >= warmup:
            rates.append(batch / (now - t))
        t, step = now, step + 1
    del it, loader
    return statistics.median(rates)


def holodex_rate(dataset: str, size: int, batch: int, steps: int, warmup: int, precision: str,
                 channels_last: bool, device: str, work: Path, log_every: int = 1) -> float:
    out = work / f"enc_{size}_{precision}_{int(channels_last)}_{device}"
    shutil.rmtree(out, ignore_errors=True)
    r = train_encoder(TrainConfig(dataset=dataset, out=str(out), algo="byol", image_size=size,
                                  steps=warmup + steps, batch_size=batch, precision=precision,
                                  channels_last=channels_last, val_episodes=[], log_every=log_every,
                                  checkpoint_every=0, device=device, seed=0,
                                  num_threads=torch.get_num_threads()))
    rows = [row["images_per_s"] for row in _curve(out)[max(1, warmup // log_every):]]
    shutil.rmtree(out, ignore_errors=True)
    del r
    return statistics.median(rows)


def _curve(out: Path) -> list[dict]:
    import json

    return json.loads((out / "curve.json").read_text())["train"]


def share_outside_model(dataset: str, size: int, batch: int, steps: int, precision: str,
                        device: str) -> float:
    """Fraction of step time spent on indexing + augmentation (synchronised timing)."""
    dev = torch.device(device)
    ds = Dataset.open(dataset)
    frames = load_frames(ds, ["cam_1"], ds.rows(), size).to(dev)
    mean, std = channel_stats(frames.cpu())
    aug = BatchAugment("holodex", mean, std, size)
    torch.manual_seed(0)
    method = build_method("byol", build_backbone("resnet18")).to(dev).to(memory_format=torch.channels_last)
    opt = torch.optim.Adam([p for p in method.parameters() if p.requires_grad], lr=3e-4)
    gen = torch.Generator(device=dev).manual_seed(0)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    t_data = t_model = 0.0
    for step in range(steps + 2):
        sync()
        t0 = time.perf_counter()
        idx = torch.randint(0, len(frames), (batch,), generator=gen, device=dev)
        b = frames.index_select(0, idx)
        v1 = aug(b, gen).contiguous(memory_format=torch.channels_last)
        v2 = aug(b, gen).contiguous(memory_format=torch.channels_last)
        sync()
        t1 = time.perf_counter()
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=precision == "bf16"):
            loss = method(v1, v2)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        method.on_step_end(step, steps + 2)
        sync()
        t2 = time.perf_counter()
        if step >= 2:
            t_data += t1 - t0
            t_model += t2 - t1
    return t_data / (t_data + t_model)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[96, 128])
    ap.add_argument("--steps", type=int, default=4, help="timed steps per run")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=1, help="rounds per configuration; best kept")
    ap.add_argument("--ref-workers", type=int, default=0,
                    help="DataLoader workers of the reference (0: in the main process)")
    ap.add_argument("--frames", type=int, default=320, help="frames in the synthetic dataset")
    ap.add_argument("--source-size", type=int, default=160, help="stored frame size, pixels")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads or os.cpu_count() or 1)

    from bench._fixtures import make_dataset

    work = Path(tempfile.mkdtemp(prefix="holodex_bench_"))
    try:
        ds_path = str(work / "ds")
        make_dataset(ds_path, episodes=4, frames=args.frames // 4, size=args.source_size)
        print(f"# BYOL ResNet-18, batch {args.batch_size}, {args.steps} timed steps "
              f"({args.warmup} warm-up), torch {torch.__version__}, {torch.get_num_threads()} "
              f"threads, {os.cpu_count()} cores; images/s (median per step)")
        print(f"{'px':>4} {'reference fp32':>15} {'ref bf16+CL':>12} {'holodex fp32':>13} "
              f"{'holodex bf16+CL':>16} {'speed-up':>9} {'same-prec':>10}", flush=True)
        for size in args.sizes:
            ds = Dataset.open(ds_path)
            mean, std = channel_stats(load_frames(ds, ["cam_1"], ds.rows(), size))
            common = (ds_path, size, args.batch_size, args.steps, args.warmup)
            best = {"ref32": 0.0, "ours32": 0.0, "ref16": 0.0, "ours16": 0.0}
            for _ in range(args.repeats):  # interleaved; the best round is the least disturbed
                for key, run in (
                        ("ref32", lambda: reference_rate(*common, args.ref_workers, False, mean, std)),
                        ("ours32", lambda: holodex_rate(*common, "fp32", False, "cpu", work)),
                        ("ref16", lambda: reference_rate(*common, args.ref_workers, True, mean, std)),
                        ("ours16", lambda: holodex_rate(*common, "bf16", True, "cpu", work))):
                    best[key] = max(best[key], run())
            ref32, ours32, ref16, ours16 = (best[k] for k in ("ref32", "ours32", "ref16", "ours16"))
            print(f"{size:>4} {ref32:>15.1f} {ref16:>12.1f} {ours32:>13.1f} {ours16:>16.1f} "
                  f"{ours16 / ref32:>8.2f}x {ours32 / ref32:>9.2f}x", flush=True)
        share = share_outside_model(ds_path, args.sizes[-1], args.batch_size, args.steps,
                                    "bf16", "cpu")
        print(f"# CPU: share of step time outside the model at {args.sizes[-1]} px, bf16: "
              f"{100 * share:.1f}%")
        if torch.cuda.is_available():
            name = torch.cuda.get_device_name()
            rate = holodex_rate(ds_path, 128, 256, 40, 10, "bf16", True, "cuda", work, log_every=10)
            share = share_outside_model(ds_path, 128, 256, 20, "bf16", "cuda")
            print(f"# CUDA ({name}): holodex BYOL ResNet-18 128 px bf16 channels_last batch 256: "
                  f"{rate:.0f} images/s; outside the model {100 * share:.1f}% of step time")
        else:
            print("# CUDA: not available, GPU figures skipped")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
