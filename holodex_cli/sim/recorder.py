"""``holodex sim record``: teacher demonstrations written as rosbag2-style MCAP recordings.

Sensors behave like a real rig's: joint states at 100 Hz and teleop commands at 50 Hz with
sub-millisecond stamp jitter; each camera free-running at 30 Hz with its own phase, about 1 ms
of stamp jitter and an occasional dropped frame; every message received (``log_time``) a
little after it was acquired (``header.stamp``). Stamps are sim time plus a fixed epoch, and
episode ``i`` starts ``i * 600`` s after the epoch, as successive takes would.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from holodex_cli import __version__
from holodex_cli.artefact_kinds import SIM_RECORDING
from holodex_cli.artifacts import atomic_directory, provenance, sha256_file
from holodex_cli.errors import UsageError
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.sim import privileged, rosbag
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.objects import select_objects
from holodex_cli.sim.scene import CAMERAS, DEPTH_CAMERAS
from holodex_cli.sim.tasks import get_task
from holodex_cli.sim.teacher import sample_params
from holodex_cli.sim.variation import check_scene
from holodex_cli.sim.world import JOINT_NAMES

log = logging.getLogger(__name__)

METADATA_NAME = "holodex.sim"
EPOCH_NS = 1_700_000_000 * 1_000_000_000  # 2023-11-14T22:13:20Z
EPISODE_SPACING_NS = 600 * 1_000_000_000


@dataclass
class RecordConfig:
    task: str
    episodes: int
    seed: int = 0
    objects: str = "train"
    image_size: int = 128
    cameras: tuple[str, ...] = CAMERAS
    depth_cameras: tuple[str, ...] = DEPTH_CAMERAS
    camera_hz: float = 30.0
    joint_state_hz: float = 100.0
    command_hz: float = 50.0
    jpeg_quality: int = 90
    camera_jitter_ms: float = 1.0  # std of the camera stamp jitter
    drop_probability: float = 0.01  # chance that a camera frame never arrives
    min_duration_s: float = 0.0  # keep recording (hand holding still) at least this long
    # clean: fixed lights and cameras, an empty table; varied: lights, textures, camera poses,
    # distractors, sensor noise and JPEG quality drawn per episode (sim.variation), which then
    # replaces `jpeg_quality`
    scene: str = "clean"
    extra: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        if self.episodes < 1:
            raise UsageError(f"`episodes` must be >= 1, got {self.episodes}")
        if not 16 <= self.image_size <= 512:
            raise UsageError(f"`image_size` must be within 16..512, got {self.image_size}")
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown or not self.cameras:
            raise UsageError(f"unknown camera(s) {unknown or '(none)'}; the sim has {', '.join(CAMERAS)}")
        bad_depth = [c for c in self.depth_cameras if c not in self.cameras]
        if bad_depth:
            raise UsageError(f"depth camera(s) {bad_depth} are not among the recorded cameras")
        if not 1 <= self.jpeg_quality <= 100:
            raise UsageError(f"`jpeg_quality` must be within 1..100, got {self.jpeg_quality}")
        check_scene(self.scene)


def _period_steps(hz: float, timestep: float, what: str) -> int:
    steps = 1.0 / (hz * timestep)
    if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
        raise UsageError(f"{what} rate {hz} Hz must divide the physics rate {1 / timestep:.0f} Hz")
    return int(round(steps))


def _publish_cameras(bag: rosbag.RosbagMcap, world, config: RecordConfig, rng, t: float,
                     t0_ns: int, next_frame: dict[str, float]) -> int:
    """Render and queue every camera frame due at sim time ``t``; returns frames dropped."""
    dropped = 0
    size = config.image_size
    quality = config.jpeg_quality if world.variation is None else world.variation.jpeg_quality
    for cam in config.cameras:
        if t + 1e-9 < next_frame[cam]:
            continue
        nominal = t0_ns + int(round(next_frame[cam] * 1e9))
        next_frame[cam] += 1.0 / config.camera_hz
        stamp = nominal + int(np.clip(rng.normal(0, config.camera_jitter_ms * 1e6), -4e6, 4e6))
        want_depth = cam in config.depth_cameras
        drop_color = rng.random() < config.drop_probability
        drop_depth = want_depth and rng.random() < config.drop_probability
        if drop_color and (drop_depth or not want_depth):
            dropped += 1 + int(want_depth)
            continue
        rgb, depth = world.render(cam, size, size, depth=want_depth and not drop_depth)
        frame_id = f"{cam}_color_optical_frame"
        if drop_color:
            dropped += 1
        else:
            bag.jpeg(rosbag.color_topic(cam), stamp, stamp + int(rng.uniform(6e6, 18e6)), rgb,
                     frame_id, quality)
        if drop_depth:
            dropped += 1
        elif depth is not None:
            bag.depth_mm(rosbag.depth_topic(cam), stamp, stamp + int(rng.uniform(8e6, 22e6)),
                         depth, frame_id)
    return dropped


def record_episode(config: RecordConfig, episode: int, path: Path, objects) -> dict[str, Any]:
    """Run the teacher for one episode and write it to ``path``; returns its summary."""
    task = get_task(config.task)
    start = start_episode(task, objects, config.seed, episode, config.image_size,
                          scene=config.scene, purpose="record")
    world, rng = start.world, start.sensor_rng
    params = sample_params(start.teacher_rng)
    teacher = task.teacher(world, params, start.teacher_rng)
    dt = world.timestep
    js_every = _period_steps(config.joint_state_hz, dt, "joint state")
    cmd_every = _period_steps(config.command_hz, dt, "command")
    t0_ns = EPOCH_NS + episode * EPISODE_SPACING_NS
    # free-running cameras, each with its own phase
    next_frame = {c: float(rng.uniform(0.0, 1.0 / config.camera_hz)) for c in config.cameras}
    size = config.image_size
    success_time = None
    dropped = 0
    prev_cmd = world.target()
    track_every = _period_steps(privileged.TRACK_HZ, dt, "object track")
    track_t: list[float] = []
    track: list[dict[str, float]] = []
    with rosbag.RosbagMcap(path) as bag:
        try:
            step = 0
            while True:
                t = world.time
                stamp = t0_ns + int(round(t * 1e9))
                if step % cmd_every == 0:
                    cmd = world.set_target(teacher.command(t))
                    jitter = int(rng.normal(0, 2e5))
                    bag.joint_state(rosbag.COMMANDED, stamp + jitter,
                                    stamp + jitter + int(rng.uniform(1e5, 6e5)), JOINT_NAMES, cmd,
                                    (cmd - prev_cmd) * config.command_hz)
                    prev_cmd = cmd
                if step % js_every == 0:
                    jitter = int(np.clip(rng.normal(0, 2e5), -8e5, 8e5))
                    bag.joint_state(rosbag.JOINT_STATES, stamp + jitter,
                                    stamp + jitter + int(rng.uniform(2e5, 1.5e6)), JOINT_NAMES,
                                    world.joint_positions(), world.joint_velocities(),
                                    world.joint_efforts())
                if step % track_every == 0:
                    track_t.append(t)
                    track.append(privileged.current_pose(task, world, start.setup))
                dropped += _publish_cameras(bag, world, config, rng, t, t0_ns, next_frame)
                if step % 10 == 0 and success_time is None and task.success(world):
                    success_time = t
                done = teacher.finished and teacher.motion.idle(t)
                limit = max(task.time_limit_s, config.min_duration_s)
                if (done and t >= config.min_duration_s) or t >= limit:
                    break
                world.step(1)
                step += 1
                if step % 50 == 0:
                    bag.flush(t0_ns + int(round((world.time - 0.05) * 1e9)))
            duration = world.time
            summary = {
                "episode": episode, "file": path.name, "object": start.setup.object.name,
                "success": success_time is not None,
                "time_to_success_s": None if success_time is None else round(success_time, 3),
                "duration_s": round(duration, 3), "dropped_frames": dropped,
            }
            metadata = {
                "task": config.task, "seed": str(config.seed), "episode": str(episode),
                "object": start.setup.object.to_json(),
                "object_pose": json.dumps(start.setup.object_pose, sort_keys=True),
                "success": "true" if success_time is not None else "false",
                "time_to_success_s": "" if success_time is None else f"{success_time:.3f}",
                "duration_s": f"{duration:.3f}",
                "teacher": json.dumps(params.to_dict(), sort_keys=True),
                "physics_hz": f"{1 / dt:.0f}", "camera_hz": f"{config.camera_hz:g}",
                "joint_state_hz": f"{config.joint_state_hz:g}", "image_size": str(size),
                "holodex_version": __version__,
                "stamp_origin_ns": str(t0_ns),  # header stamp of sim time 0
                "scene": config.scene,
                privileged.TRACK_KEY: privileged.encode_track(track_t, track),
            }
            if start.variation is not None:
                metadata["scene_variation"] = start.variation.to_json()
            bag.close({METADATA_NAME: metadata})
            summary["messages"] = dict(sorted(bag.counts.items()))
        finally:
            world.close()
    return summary


def record(config: RecordConfig, out: str | Path, *, overwrite: bool = False,
           progress: ProgressFactory = null_progress) -> dict[str, Any]:
    """Record ``config.episodes`` teacher episodes into the directory ``out``; returns the manifest."""
    config.validate()
    task = get_task(config.task)
    objects = select_objects(task.catalogue, config.objects, task.name)
    out = Path(out)
    digits = max(4, int(math.log10(max(config.episodes, 1))) + 1)
    episodes = []
    with atomic_directory(out, overwrite) as tmp:
        with progress(f"record {config.task}", total=config.episodes, unit="ep") as bar:
            for i in range(config.episodes):
                path = tmp / f"episode_{i:0{digits}d}.mcap"
                summary = record_episode(config, i, path, objects)
                summary["sha256"] = sha256_file(path)
                episodes.append(summary)
                bar.advance(1, ok=sum(e["success"] for e in episodes))
                if not summary["success"]:
                    log.warning("episode %d (%s): the teacher failed; it is kept, marked "
                                "success=false", i, summary["object"])
        successes = sum(e["success"] for e in episodes)
        manifest = SIM_RECORDING.write_manifest(
            tmp,
            config=asdict(config), provenance=provenance(),
            task={"name": task.name, "description": task.description,
                  "time_limit_s": task.time_limit_s},
            objects=[json.loads(o.to_json()) for o in objects],
            joint_names=JOINT_NAMES,
            topics={"joint_states": rosbag.JOINT_STATES, "commanded": rosbag.COMMANDED,
                    "color": {c: rosbag.color_topic(c) for c in config.cameras},
                    "depth": {c: rosbag.depth_topic(c) for c in config.depth_cameras}},
            episodes=episodes, num_episodes=len(episodes), successes=successes,
            success_rate=successes / len(episodes),
        )
    return manifest
