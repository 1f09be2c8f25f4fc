"""What in the pixels tells the object's pose across demos? Retrieval by raw pixels, no network.

Leave one demo out, as ``bench/retrieval_offline.py``: for a sample of a sim-recorded dataset's
frames, the nearest frame of the other demos under each pixel representation, and its error
against the query's privileged object pose (degrees of yaw, median and mean). Representations:
every camera or one, the whole frame or a region of interest (``--roi CAM=x,y,w,h`` in stored
pixels), colour or gray, and each image standardised by its own mean and spread (what removes a
light's brightness and contrast) or not. A row that beats the encoders of ``retrieval_offline``
says what an encoder should keep; one at the random frame's level says it is not in the pixels.

    python bench/pixel_retrieval.py DATASET --task can-spin \\
        --roi cam_1=32,8,64,64 --roi cam_2=28,36,64,64 --roi cam_3=32,28,64,64
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def features(images: dict[str, np.ndarray], cams: list[str], roi: dict[str, tuple[int, ...]],
             size: int, gray: bool, standardise: bool) -> np.ndarray:
    import cv2

    out = []
    for cam in cams:
        x = images[cam]
        if cam in roi:
            left, top, w, h = roi[cam]
            x = x[:, top:top + h, left:left + w]
        x = np.stack([cv2.resize(im, (size, size), interpolation=cv2.INTER_AREA) for im in x])
        x = x.astype(np.float32)
        if gray:
            x = x.mean(-1)
        f = x.reshape(len(x), -1)
        if standardise:
            f = (f - f.mean(1, keepdims=True)) / (f.std(1, keepdims=True) + 1e-6)
        out.append(f / np.sqrt(f.shape[1]))  # each camera weighs the same
    return np.concatenate(out, 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--task", required=True)
    ap.add_argument("--roi", action="append", default=[], help="CAM=x,y,w,h (repeatable)")
    ap.add_argument("--size", type=int, default=32, help="pixels per side after the crop")
    ap.add_argument("--queries", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from holodex_cli.io.dataset import Dataset
    from holodex_cli.sim import privileged
    from holodex_cli.sim.tasks import get_task

    ds, task = Dataset.open(args.dataset), get_task(args.task)
    roi = {}
    for text in args.roi:
        cam, _, box = text.partition("=")
        roi[cam] = tuple(int(v) for v in box.split(","))
    poses, objects = privileged.dataset_poses(ds), privileged.dataset_objects(ds)
    rows = np.array([r for r in range(ds.num_frames) if poses[r] is not None], dtype=np.int64)
    if not len(rows):
        raise SystemExit(f"{args.dataset}: no privileged object track (not a sim recording)")
    episode = np.asarray(ds.episode_index)[rows]
    table = {k: np.array([poses[r][k] for r in rows]) for k in poses[rows[0]]}
    queries = np.random.default_rng(args.seed).choice(len(rows), min(args.queries, len(rows)), replace=False)
    images = {c: np.asarray(ds.images(c))[rows] for c in ds.cameras}

    def yaw_error(q: int, j: int) -> float:
        e = privileged.pose_error(task, poses[rows[q]], {k: v[[j]] for k, v in table.items()},
                                  objects[rows[q]], [objects[rows[j]]])
        return float(np.asarray(e.get("yaw_deg", e.get("angle_deg", 0.0))).ravel()[0])

    variants = [("every camera", list(ds.cameras), False, False, False),
                ("every camera, standardised", list(ds.cameras), False, False, True)]
    if roi:
        variants += [("ROIs", list(roi), True, False, False),
                     ("ROIs, gray, standardised", list(roi), True, True, True)]
        variants += [(f"{cam} ROI, gray, standardised", [cam], True, True, True) for cam in roi]
    print(f"{args.dataset}: {len(rows)} frames of {len(set(episode.tolist()))} demos, task {task.name}; "
          f"{args.size} px; the nearest frame of the other demos, yaw error against the query's")
    for name, cams, use_roi, gray, standardise in variants:
        f = features(images, cams, roi if use_roi else {}, args.size, gray, standardise)
        errs = []
        for q in queries:
            d = ((f - f[q]) ** 2).sum(1)
            d[episode == episode[q]] = np.inf
            errs.append(yaw_error(q, int(np.argmin(d))))
        print(f"  {name:<34} median {np.median(errs):5.1f} deg  mean {np.mean(errs):5.1f}  ({len(errs)} queries)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
