"""Benchmark ``holodex ingest`` against the naive baseline on a generated recording.

Recording: 60 s, 3 cameras 640x480 JPEG at 30 Hz (sensor_msgs/CompressedImage), 16 joint states
at 300 Hz, ROS 2 CDR in zstd-chunked MCAP (mcap_ros2's writer defaults). Baseline: iterate every
message with the ``mcap`` reader and decode every image with OpenCV (the JointStates are not even
decoded, which favours the baseline). Ingest: ``holodex_cli.io.ingest.ingest`` at 5 Hz.

Each run is a separate subprocess so its wall time and peak RSS (``os.wait4``) are its own.

    python bench/bench_ingest.py [--workdir DIR] [--duration 60] [--size 224]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _subprocess import run_python  # noqa: E402

BASELINE = r"""
import sys, cv2, numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
factory = DecoderFactory()
decoders = {}
n_img = n = 0
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        n += 1
        if schema.name == "sensor_msgs/msg/CompressedImage":
            dec = decoders.get(channel.id) or decoders.setdefault(channel.id, factory.decoder_for("cdr", schema))
            img = cv2.imdecode(np.frombuffer(dec(message.data).data, np.uint8), cv2.IMREAD_COLOR)
            n_img += 1
print(n, n_img)
"""

INGEST = r"""
import sys, json
from holodex_cli.io.ingest import IngestConfig, ingest
size = int(sys.argv[3]) if sys.argv[3] != "none" else None
s = ingest([sys.argv[1]], sys.argv[2], IngestConfig(hz=5.0, size=size), overwrite=True)
print(json.dumps({"frames": s["num_frames"], "dropped": s["dropped_ticks"]}))
"""


def generate(path: Path, duration: float, seed: int = 0) -> None:
    import cv2
    import numpy as np
    from mcap_ros2.writer import Writer

    sys.path.insert(0, str(ROOT))
    from holodex_cli.io.ros2_schemas import SCHEMAS, header

    rng = np.random.default_rng(seed)
    pool = []  # 30 distinct textured frames per camera, cycled (decode cost is what matters)
    for cam in range(3):
        frames = []
        for i in range(30):
            img = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), (0, 0), 2.0)
            frames.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
        pool.append(frames)
    t0 = 1_700_000_000 * 10**9
    names = [f"joint_{i}" for i in range(16)]
    with open(path, "wb") as f:
        w = Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState", SCHEMAS["sensor_msgs/msg/JointState"])
        ci = w.register_msgdef("sensor_msgs/msg/CompressedImage", SCHEMAS["sensor_msgs/msg/CompressedImage"])
        events = [(t0 + int(k * 1e9 / 300), -1, k) for k in range(int(duration * 300))]
        events += [(t0 + int(i * 1e9 / 30) + cam * 1_000_000, cam, i)
                   for cam in range(3) for i in range(int(duration * 30))]
        for ns, cam, i in sorted(events):
            if cam < 0:
                t = i / 300
                pos = [float(np.sin(t + j)) for j in range(16)]
                w.write_message("/joint_states", js, {"header": header(ns), "name": names, "position": pos,
                                                      "velocity": [], "effort": []}, log_time=ns + 200_000)
            else:
                w.write_message(f"/cam_{cam + 1}/color/image_raw/compressed", ci,
                                {"header": header(ns), "format": "jpeg", "data": pool[cam][i % 30]},
                                log_time=ns + 5_000_000)
        w.finish()


def run(code: str, *args: str) -> tuple[float, float, str]:
    """Wall seconds, peak RSS (MB) and stdout of ``python -c code args``."""
    m = run_python(code, *args)
    return m.wall_s, m.peak_rss_mb, m.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--size", type=int, default=224, help="also ingest with --size S (0: skip)")
    args = ap.parse_args()
    work = args.workdir or Path(tempfile.mkdtemp(prefix="holodex-bench-"))
    work.mkdir(parents=True, exist_ok=True)
    rec = work / f"bench_{int(args.duration)}s.mcap"
    if not rec.exists():
        t = time.perf_counter()
        generate(rec, args.duration)
        print(f"generated {rec} in {time.perf_counter() - t:.1f} s")
    mb = rec.stat().st_size / 1e6
    print(f"recording: {mb:.1f} MB, {args.duration:.0f} s, 3 x 640x480 JPEG @ 30 Hz + 16 joints @ 300 Hz")
    run(BASELINE, str(rec))  # warm the page cache so neither run pays for the first read
    base_wall, base_rss, base_out = run(BASELINE, str(rec))
    print(f"baseline (read all + cv2.imdecode all): {base_wall:6.2f} s  {mb / base_wall:7.1f} MB/s  "
          f"peak RSS {base_rss:6.0f} MB  ({base_out.split()[1]} images)")
    floor_wall, floor_rss, _ = run("import torch")
    print(f"(import torch alone: {floor_wall:.2f} s, peak RSS {floor_rss:.0f} MB: a floor for any run that "
          f"crops/resizes, since imageops.crop_resize is torch)")
    variants = [("none", "full size")] + ([(str(args.size), f"--size {args.size}")] if args.size else [])
    for size, label in variants:
        out = work / "dataset"
        wall, rss, text = run(INGEST, str(rec), str(out), size)
        info = json.loads(text.splitlines()[-1])
        print(f"ingest 5 Hz ({label:>10}):              {wall:6.2f} s  {mb / wall:7.1f} MB/s  "
              f"peak RSS {rss:6.0f} MB  ratio {wall / base_wall:.2f}x baseline  ({info['frames']} frames)")
        shutil.rmtree(out, ignore_errors=True)
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
