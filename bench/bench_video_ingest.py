"""Benchmark ``holodex ingest`` of video streams against decoding every frame to RGB with PyAV.

Recording (generated into a temp dir): 60 s, 3 cameras 640x480 H.264 at 30 fps (libx264
veryfast, CRF 23, keyframe every 30 frames, a moving blurred-noise texture), 16 joint states at
300 Hz, in two forms:

- ``mcap``: Foxglove ``CompressedVideo`` (protobuf) channels inside the MCAP; no B-frames, as
  Foxglove requires.
- ``mp4``: one ``<topic with dots>.mp4`` per camera in a folder named after a states-only MCAP;
  x264's default 3 B-frames.

Baseline: decode every frame of every camera with PyAV (frame+slice threads, as ingest uses)
and convert it to RGB (``to_ndarray(format="rgb24")``). Ingest: ``holodex_cli.io.ingest.ingest``
at 5 Hz, full size. Each run is a subprocess so that its wall time and peak RSS (``os.wait4``)
are its own; the baseline runs once first to warm the page cache.

    python bench/bench_video_ingest.py [--workdir DIR] [--duration 60] [--forms mcap,mp4]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _subprocess import run_python  # noqa: E402
W, H, FPS, CAMS = 640, 480, 30, 3
T0 = 1_700_000_000 * 10**9
CPU = [0.0]  # CPU seconds of the last run (steadier than wall time on a shared machine)

BASELINE_MCAP = r"""
import sys, av
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
factory, decoders, contexts, n = DecoderFactory(), {}, {}, 0
with open(sys.argv[1], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
        if schema.name != "foxglove.CompressedVideo":
            continue
        dec = decoders.get(channel.id) or decoders.setdefault(channel.id, factory.decoder_for("protobuf", schema))
        ctx = contexts.get(channel.id)
        if ctx is None:
            ctx = contexts[channel.id] = av.CodecContext.create("h264", "r")
            ctx.thread_type, ctx.thread_count = "AUTO", 0
        for frame in ctx.decode(av.Packet(dec(message.data).data)):
            frame.to_ndarray(format="rgb24"); n += 1
for ctx in contexts.values():
    for frame in ctx.decode(None):
        frame.to_ndarray(format="rgb24"); n += 1
print(n)
"""

BASELINE_MP4 = r"""
import sys, av
n = 0
for path in sys.argv[1:]:
    with av.open(path) as c:
        st = c.streams.video[0]
        st.thread_type, st.codec_context.thread_count = "AUTO", 0
        for frame in c.decode(st):
            frame.to_ndarray(format="rgb24"); n += 1
print(n)
"""

INGEST = r"""
import sys, json
from holodex_cli.io.ingest import IngestConfig, ingest
s = ingest([sys.argv[1]], sys.argv[2], IngestConfig(hz=5.0), overwrite=True)
print(json.dumps({"frames": s["num_frames"], "dropped": s["dropped_ticks"]}))
"""


def _textures(seed: int = 0) -> list:
    import cv2
    import numpy as np

    rng = np.random.default_rng(seed)
    return [cv2.GaussianBlur(rng.integers(0, 255, (2 * H, 2 * W, 3), dtype=np.uint8), (0, 0), 2.0)
            for _ in range(CAMS)]


def _encoder(bframes: int):
    import av

    ctx = av.CodecContext.create("libx264", "w")
    ctx.width, ctx.height, ctx.pix_fmt = W, H, "yuv420p"
    ctx.time_base, ctx.framerate = Fraction(1, 1_000_000), Fraction(FPS, 1)
    ctx.options = {"g": str(FPS), "bf": str(bframes), "preset": "veryfast", "crf": "23"}
    return ctx


def _frames(tex, n: int):
    import av
    import numpy as np

    for i in range(n):
        y, x = (3 * i) % H, (5 * i) % W
        f = av.VideoFrame.from_ndarray(np.ascontiguousarray(tex[y:y + H, x:x + W]), format="rgb24")
        f.pts = int(i * 1_000_000 / FPS)
        yield f


def _states(w, duration: float, records: list) -> None:
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from holodex_cli.io.ros2_schemas import SCHEMAS, header
    from bench._fixtures import cdr_encode

    sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", SCHEMAS["sensor_msgs/msg/JointState"].encode())
    cid = w.register_channel("/joint_states", "cdr", sid)
    names = [f"joint_{j}" for j in range(16)]
    times = [T0 + int(k * 1e9 / 300) for k in range(int(duration * 300) + 1)]
    msgs = [{"header": header(ns), "name": names, "position": [float(np.sin(k / 300 + j)) for j in range(16)],
             "velocity": [], "effort": []} for k, ns in enumerate(times)]
    records += [(ns + 200_000, cid, data) for ns, data in zip(times, cdr_encode("sensor_msgs/msg/JointState", msgs))]


def generate(work: Path, duration: float, forms: list[str]) -> dict[str, Path]:
    import av
    from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import register_schema

    n = int(duration * FPS) + 1
    out: dict[str, Path] = {}
    textures = _textures()
    if "mcap" in forms:
        path = out["mcap"] = work / "bench_video.mcap"
        with open(path, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="holodex-bench")
            records: list = []
            _states(w, duration, records)
            sid = register_schema(w, CompressedVideo)
            for cam, tex in enumerate(textures):
                cid = w.register_channel(f"/cam_{cam + 1}/video", "protobuf", sid)
                ctx = _encoder(0)
                packets = [p for fr in _frames(tex, n) for p in ctx.encode(fr)] + list(ctx.encode(None))
                for p in packets:
                    ns = T0 + int(p.pts) * 1000 + cam * 1_000_000
                    msg = CompressedVideo(timestamp=Timestamp(seconds=ns // 10**9, nanos=ns % 10**9),
                                          frame_id=f"cam_{cam + 1}", data=bytes(p), format="h264")
                    records.append((ns + 5_000_000, cid, msg.SerializeToString()))
            for seq, (t, c, data) in enumerate(sorted(records, key=lambda r: r[0])):
                w.add_message(c, log_time=t, data=data, publish_time=t, sequence=seq)
            w.finish()
    if "mp4" in forms:
        path = out["mp4"] = work / "bench_states.mcap"
        with open(path, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="ros2", library="holodex-bench")
            records = []
            _states(w, duration, records)
            for seq, (t, c, data) in enumerate(sorted(records, key=lambda r: r[0])):
                w.add_message(c, log_time=t, data=data, publish_time=t, sequence=seq)
            w.finish()
        folder = path.with_suffix("")
        folder.mkdir(exist_ok=True)
        for cam, tex in enumerate(textures):
            with av.open(str(folder / f"cam_{cam + 1}.color.image_raw.mp4"), "w") as c:
                st = c.add_stream("libx264", rate=FPS)
                st.width, st.height, st.pix_fmt = W, H, "yuv420p"
                st.codec_context.time_base = st.time_base = Fraction(1, 1_000_000)
                st.options = {"g": str(FPS), "bf": "3", "preset": "veryfast", "crf": "23"}
                for fr in _frames(tex, n):
                    fr.time_base = st.time_base
                    for p in st.encode(fr):
                        c.mux(p)
                for p in st.encode():
                    c.mux(p)
    return out


def run(code: str, *args: str) -> tuple[float, float, str]:
    """Wall seconds, peak RSS (MB) and stdout of ``python -c code args`` (CPU seconds in ``CPU``)."""
    m = run_python(code, *args)
    CPU[0] = m.cpu_s
    return m.wall_s, m.peak_rss_mb, m.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--forms", default="mcap,mp4", help="mcap (CompressedVideo), mp4 (beside), or both")
    ap.add_argument("--generate", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    forms = [f for f in args.forms.split(",") if f]
    work = args.workdir or Path(tempfile.mkdtemp(prefix="holodex-bench-video-"))
    work.mkdir(parents=True, exist_ok=True)
    if args.generate:  # (a child: the parent stays small, so its children's peak RSS is their own)
        print(json.dumps({k: str(v) for k, v in generate(work, args.duration, forms).items()}))
        return
    t = time.perf_counter()
    _, _, text = run("import runpy, sys; sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')",
                     str(Path(__file__).resolve()), "--generate", "--workdir", str(work),
                     "--duration", str(args.duration), "--forms", ",".join(forms))
    recs = {k: Path(v) for k, v in json.loads(text.splitlines()[-1]).items()}
    print(f"generated {', '.join(forms)} in {time.perf_counter() - t:.1f} s ({args.duration:.0f} s, {CAMS} x "
          f"{W}x{H} H.264 @ {FPS} fps, GOP {FPS}, 16 joints @ 300 Hz)")
    results = {}
    for form, rec in recs.items():
        if form == "mcap":
            code, base_args, label = BASELINE_MCAP, [str(rec)], "CompressedVideo in MCAP, no B-frames"
            mb = rec.stat().st_size / 1e6
        else:
            files = sorted(str(p) for p in rec.with_suffix("").glob("*.mp4"))
            code, base_args, label = BASELINE_MP4, files, "MP4 beside, 3 B-frames"
            mb = sum(Path(p).stat().st_size for p in files) / 1e6
        run(code, *base_args)  # warm the page cache
        base_wall, base_rss, n = run(code, *base_args)
        base_cpu = CPU[0]
        wall, rss, text = run(INGEST, str(rec), str(work / f"dataset_{form}"))
        cpu = CPU[0]
        info = json.loads(text.splitlines()[-1])
        shutil.rmtree(work / f"dataset_{form}", ignore_errors=True)
        ratio = wall / base_wall
        print(f"[{form}] {label}, {mb:.1f} MB of video")
        print(f"  baseline (decode all {n} frames to RGB): {base_wall:6.2f} s wall  {base_cpu:6.2f} s CPU  "
              f"peak RSS {base_rss:5.0f} MB")
        print(f"  ingest 5 Hz ({info['frames']} rows x {CAMS} cams):   {wall:6.2f} s wall  {cpu:6.2f} s CPU  "
              f"peak RSS {rss:5.0f} MB  ratio {ratio:.2f}x wall, {cpu / base_cpu:.2f}x CPU (target <= 0.70x; "
              f"RSS <= 500 MB)  dropped {info['dropped'] or 'none'}")
        results[form] = {"baseline_s": round(base_wall, 3), "ingest_s": round(wall, 3), "ratio": round(ratio, 3),
                         "baseline_cpu_s": round(base_cpu, 3), "ingest_cpu_s": round(cpu, 3),
                         "cpu_ratio": round(cpu / base_cpu, 3), "peak_rss_mb": round(rss),
                         "baseline_rss_mb": round(base_rss), "frames": info["frames"]}
    print(json.dumps(results))
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
