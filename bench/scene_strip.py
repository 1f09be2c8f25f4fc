"""The README's picture of clean against varied scenes (``--scene clean|varied``).

    python bench/scene_strip.py --out docs/images/scenes_clean_vs_varied.png

Top row: cam_1's first frame of an episode on a clean scene (rotate's episode 0, can-spin's 1,
spin's 2: three different draws); bottom row: the same episodes on varied scenes as
``sim record --scene varied`` draws them (lights, textures, camera pose and field of view,
distractors, sensor noise and the recorder's JPEG). The start states are the same in both
rows: only the scene differs. About 1 s on 2 cores.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from holodex_cli.manifests import atomic_file
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.objects import select_objects
from holodex_cli.sim.tasks import get_task

TILES = (("rotate", 0), ("can-spin", 1), ("spin", 2))  # (task, episode)


def frame(task_name: str, scene: str, seed: int, episode: int, size: int) -> np.ndarray:
    task = get_task(task_name)
    objects = select_objects(task.catalogue, "train", task.name)
    start = start_episode(task, objects, seed, episode, size, scene=scene, purpose="record")
    try:
        rgb = start.world.render("cam_1", size, size)[0]
        return rgb if start.variation is None else start.variation.compress(rgb)
    finally:
        start.world.close()


def strip(tiles=TILES, seed: int = 0, size: int = 120) -> np.ndarray:
    rows = [np.concatenate([frame(t, scene, seed, episode, size) for t, episode in tiles], axis=1)
            for scene in ("clean", "varied")]
    return np.concatenate(rows, axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/images/scenes_clean_vs_varied.png"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=120)
    args = ap.parse_args()
    image = strip(seed=args.seed, size=args.size)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise SystemExit("PNG encoding failed")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(args.out) as f:
        f.write(buf.tobytes())
    print(f"{args.out}: {image.shape[1]}x{image.shape[0]} px, {len(buf) // 1024} KiB")


if __name__ == "__main__":
    main()
