"""Benchmark ``holodex ingest`` of video streams against decoding every frame to RGB with PyAV.

Recording (generated into a temp dir): 60 s, 3 cameras 640x480 H.264 at 30 fps (libx264
veryfast, CRF 23, keyframe every 30 frames, a moving blurred-noise texture), 16 joint states at
300 Hz, in two forms:

- ``mcap``: Foxglove ``CompressedVideo`` (protobuf) channels inside the MCAP; no B-frames, as
  Foxglove requires.
- ``mp4``: one ``<topic with dots>.mp4`` per camera in a folder named after a states-only MCAP;
  x264's default 3 B-frames.

Baseline: decode every frame of every camera with PyAV (frame+slice threads, as ingest uses)
and convert it to RGB (``to_ndarray(format="rgb24")``). Also measured, to show where the time
goes: the same decode without the RGB conversion ("decode only"). Ingest:
``holodex_cli.io.ingest.ingest`` at 5 Hz, full size; it reports how many packets it fed to the
decoders (an inter-frame codec must decode every reference frame from the keyframe before a
kept frame up to it). Each run is a subprocess so that its wall time and peak RSS
(``os.wait4``) are its own; the baseline runs once first to warm the page cache, then the runs
are interleaved ``--repeat`` times and medians reported (wall time on a shared machine is
noisy: the load average is printed, and CPU seconds are steadier). ``--compare-root DIR``
also runs the ingest of another checkout (e.g. ``git archive`` of main), interleaved, for a
before/after in one run; ``--reuse`` keeps recordings already generated in ``--workdir``.

    python bench/bench_video_ingest.py [--workdir DIR [--reuse]] [--duration 60] [--forms mcap,mp4]
                                       [--repeat 3] [--compare-root DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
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
from holodex_cli.io import video_decode
from holodex_cli.io.ingest import IngestConfig, ingest
counts = [0, 0]  # packets fed to / kept from the decoders (every GopDecoder ends with a flush)
_flush = video_decode.GopDecoder.flush
def flush(self):
    out = _flush(self)
    counts[0] += self.decoded; counts[1] += self.skipped
    return out
video_decode.GopDecoder.flush = flush
s = ingest([sys.argv[1]], sys.argv[2], IngestConfig(hz=5.0), overwrite=True)
print(json.dumps({"frames": s["num_frames"], "dropped": s["dropped_ticks"], "decoded": counts[0],
                  "skipped": counts[1]}))
"""


def decode_only(code: str) -> str:
    """A baseline without its RGB conversion."""
    out = code.replace('frame.to_ndarray(format="rgb24"); n += 1', "n += 1")
    assert out != code
    return out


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


def run(code: str, *args: str, root: Path | None = None) -> tuple[float, float, str]:
    """Wall seconds, peak RSS (MB) and stdout of ``python -c code args`` (CPU seconds in ``CPU``)."""
    m = run_python(code, *args, root=root)
    CPU[0] = m.cpu_s
    return m.wall_s, m.peak_rss_mb, m.stdout


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--reuse", action="store_true", help="use the recordings already in --workdir")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--forms", default="mcap,mp4", help="mcap (CompressedVideo), mp4 (beside), or both")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds (medians are reported)")
    ap.add_argument("--compare-root", type=Path, default=None,
                    help="also run the ingest of this checkout (a 'before'), interleaved")
    ap.add_argument("--generate", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    forms = [f for f in args.forms.split(",") if f]
    work = args.workdir or Path(tempfile.mkdtemp(prefix="holodex-bench-video-"))
    work.mkdir(parents=True, exist_ok=True)
    if args.generate:  # (a child: the parent stays small, so its children's peak RSS is their own)
        print(json.dumps({k: str(v) for k, v in generate(work, args.duration, forms).items()}))
        return
    if args.repeat < 1:
        raise SystemExit("--repeat must be >= 1")
    if args.compare_root is not None and not (args.compare_root / "holodex_cli").is_dir():
        raise SystemExit(f"--compare-root {args.compare_root}: no holodex_cli package there")
    print(f"{_load()} ({os.cpu_count()} CPUs)")
    paths = {"mcap": work / "bench_video.mcap", "mp4": work / "bench_states.mcap"}
    if args.reuse and all(paths[f].is_file() for f in forms):
        recs = {f: paths[f] for f in forms}
        print(f"reusing {', '.join(str(p) for p in recs.values())}")
    else:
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
        runs: dict[str, list[tuple[float, float, float]]] = {}  # name -> [(wall, cpu, rss)]
        infos: dict[str, dict] = {}
        steps = [("baseline", code, base_args, None), ("decode only", decode_only(code), base_args, None),
                 ("ingest", INGEST, None, None)]
        if args.compare_root is not None:
            steps.append(("ingest (compare-root)", INGEST, None, args.compare_root.resolve()))
        run(code, *base_args)  # warm the page cache
        for _ in range(args.repeat):
            for name, c, a, root in steps:
                out = work / f"dataset_{form}"
                wall, rss, text = run(c, *(a if a is not None else [str(rec), str(out)]), root=root)
                shutil.rmtree(out, ignore_errors=True)
                runs.setdefault(name, []).append((wall, CPU[0], rss))
                if a is None:
                    infos[name] = json.loads(text.splitlines()[-1])
                else:
                    infos[name] = {"frames": int(text.splitlines()[-1])}
        med = {k: (statistics.median(r[0] for r in v), statistics.median(r[1] for r in v), max(r[2] for r in v))
               for k, v in runs.items()}
        bw, bc, _ = med["baseline"]
        print(f"[{form}] {label}, {mb:.1f} MB of video; medians of {args.repeat} interleaved rounds; {_load()}")
        res: dict = {"load_avg": [round(x, 2) for x in os.getloadavg()]}
        for name, (wall, cpu, rss) in med.items():
            info = infos[name]
            if name in ("baseline", "decode only"):
                rgb = " to RGB" if name == "baseline" else ", no RGB"
                what = f"{name} (decode all {info['frames']} frames{rgb})"
            else:
                dec = info.get("decoded")
                fed = f", decoded {dec}/{dec + info['skipped']} packets" if dec is not None else ""
                what = f"{name} 5 Hz ({info['frames']} rows x {CAMS} cams{fed}, dropped {info['dropped'] or 'none'})"
            per = ", ".join(f"{r[0] / b[0]:.2f}" for r, b in zip(runs[name], runs["baseline"]))
            print(f"  {what}:\n    {wall:6.2f} s wall  {cpu:6.2f} s CPU  peak RSS {rss:5.0f} MB  "
                  f"{wall / bw:.2f}x wall (rounds: {per}), {cpu / bc:.2f}x CPU")
            res[name] = {"wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "peak_rss_mb": round(rss),
                         "ratio": round(wall / bw, 3), "cpu_ratio": round(cpu / bc, 3),
                         "rounds_wall_s": [round(r[0], 3) for r in runs[name]], **info}
        w, c, r = med["ingest"]
        ok = w / bw <= 0.70 and r <= 500
        print(f"  target: ingest <= 0.70x the baseline's wall time, peak RSS <= 500 MB: "
              f"{w / bw:.2f}x wall ({c / bc:.2f}x CPU), {r:.0f} MB: {'met' if ok else 'NOT met'}"
              f"{' on wall time only (CPU says otherwise: a shared machine?)' if ok and c / bc > 0.70 else ''}")
        dec, cpu_dec = infos["ingest"].get("decoded"), med["decode only"][1]
        if dec:  # what decoding alone costs ingest, at the decode-only run's mean CPU per frame
            floor = cpu_dec * dec / infos["decode only"]["frames"]
            print(f"  floor: decoding the {dec} packets ingest needs ~ {floor:.2f} s CPU = {floor / bc:.2f}x the "
                  f"baseline's CPU (at the mean cost per frame; more where the skipped ones are cheap B-frames)")
        results[form] = res
    print(json.dumps(results))
    if args.workdir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
