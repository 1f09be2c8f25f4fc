"""Closed-loop scoring of a policy in the simulated rig, as a robot would run it.

At the policy's rate (5 Hz unless it says otherwise) the loop renders the cameras the policy
names at the sizes it expects, passes them with the current joint state (in the policy's joint
order), and sets ``state + action`` as the PD target until the task succeeds or its time
limit passes. The target moves linearly from the previous one to the new one over the control
period (``ramp``, the default), as a position controller with a trajectory interpolator would,
and as the teacher's own commands moved while it was recorded; ``ramp=False`` steps it once per
tick (the PD loop then pulls the fingers towards it at once). Stepped, a target read from the
demo's commands arrives as a jolt the teacher never gave: measured on the development seeds
(docs/results.md) the commanded targets gained only when ramped.

Works with anything that implements ``holodex_cli.policy.PolicyLike``: a loaded bundle, an
in-memory policy (the ablation stage), or the references in ``sim.references``.
"""

from __future__ import annotations

import logging
import statistics
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from holodex_cli.errors import UsageError
from holodex_cli.progress import ProgressFactory, null_progress
from holodex_cli.sim import privileged
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.objects import select_objects
from holodex_cli.sim.references import reference_policy
from holodex_cli.sim.retrieval_quality import RetrievalProbe
from holodex_cli.sim.scene import CAMERAS
from holodex_cli.sim.tasks import Task, get_task
from holodex_cli.sim.trace import EpisodeTrace
from holodex_cli.sim.variation import check_scene
from holodex_cli.sim.world import JOINT_NAMES
from holodex_cli.stats import wilson_interval

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 5.0
VIDEO_CAMERA = "cam_1"
VIDEO_FPS = 10.0
SUCCESS_CHECK_STEPS = 10  # physics steps between success checks (20 ms)


@dataclass
class EpisodeOutcome:
    episode: int
    object: str
    success: bool
    time_to_success_s: float | None
    duration_s: float
    policy_steps: int
    progress: float
    failure: str | None = None  # why it failed (Task.failure: "dropped", "tipped over", ...)


@dataclass
class EvalResult:
    task: str
    policy: str
    seed: int
    objects: list[str]
    episodes: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    time_to_success_s: dict[str, float | None]
    rate_hz: float
    time_limit_s: float
    outcomes: list[EpisodeOutcome] = field(default_factory=list)
    failures: dict[str, int] = field(default_factory=dict)  # failed episodes per reason, most first
    video: str | None = None
    trace: str | None = None  # the tick-by-tick trace file (sim.trace), when asked for
    # retrieval policies: privileged pose error of the acted-on demo frame vs the best one
    retrieval: dict[str, Any] | None = None
    control: str = "ramp"  # how targets reach the PD loop: ramp (over each tick) | step (once per tick)
    scene: str = "clean"  # clean | varied (sim.variation: drawn from the eval's own seed stream)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def failure_counts(outcomes: Sequence[EpisodeOutcome]) -> dict[str, int]:
    """Failed episodes per reason, the most common first (ties in name order)."""
    counts = Counter(o.failure or "failed" for o in outcomes if not o.success)
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def check_policy(policy) -> tuple[np.ndarray, float]:
    """Validate a policy against the rig; returns (sim index of each policy joint, rate)."""
    missing = [a for a in ("cameras", "camera_shapes", "joint_names", "act", "reset")
               if not hasattr(policy, a)]
    if missing:
        raise UsageError(f"policy {type(policy).__name__} lacks {', '.join(missing)}; it must "
                         "implement holodex_cli.policy.PolicyLike")
    unknown = [c for c in policy.cameras if c not in CAMERAS]
    if unknown:
        raise UsageError(f"the policy needs camera(s) {', '.join(unknown)} that the sim does not "
                         f"have; the sim renders {', '.join(CAMERAS)}")
    for cam in policy.cameras:
        shape = policy.camera_shapes.get(cam)
        if shape is None or len(shape) != 2 or not all(16 <= int(s) <= 512 for s in shape):
            raise UsageError(f"the policy's image size for {cam} is {shape}; the sim renders "
                             "(height, width) within 16..512")
    names = list(policy.joint_names)
    if len(names) != len(JOINT_NAMES):
        raise UsageError(f"the policy's state has {len(names)} joints, the sim's Allegro hand has "
                         f"{len(JOINT_NAMES)} ({JOINT_NAMES[0]} .. {JOINT_NAMES[-1]})")
    foreign = [n for n in names if n not in JOINT_NAMES]
    if foreign or len(set(names)) != len(names):
        raise UsageError(f"the policy's joint names do not match the sim's hand (unknown or "
                         f"repeated: {', '.join(foreign) or 'duplicates'}); expected "
                         f"{JOINT_NAMES[0]} .. {JOINT_NAMES[-1]}")
    rate = float(getattr(policy, "rate_hz", None) or DEFAULT_RATE_HZ)
    if not 0.5 <= rate <= 100:
        raise UsageError(f"the policy's rate {rate} Hz is outside 0.5..100 Hz")
    return np.array([JOINT_NAMES.index(n) for n in names]), rate


def recorded_task(policy, demos: str | Path | None = None) -> str | None:
    """The sim task the demos (or the dataset a bundle was built from) were recorded on."""
    from holodex_cli.sim.retrieval_quality import dataset_path_of

    path = demos or dataset_path_of(policy)
    if path is None or not Path(path).is_dir():
        return None
    from holodex_cli.io.dataset import Dataset

    try:
        dataset = Dataset.open(path)
    except Exception:  # noqa: BLE001 - a moved or rewritten dataset: ask for --task instead
        return None
    tasks = privileged.recorded_tasks(dataset)
    return tasks.pop() if len(tasks) == 1 else None


def _describe(policy) -> str:
    return getattr(policy, "name", None) or type(policy).__name__


def run_episode(policy, task: Task, objects, seed: int, episode: int, joint_index: np.ndarray,
                rate: float, video=None, probe: RetrievalProbe | None = None,
                ramp: bool = True, trace: EpisodeTrace | None = None,
                scene: str = "clean") -> EpisodeOutcome:
    sizes = [max(policy.camera_shapes[c]) for c in policy.cameras] + [128]
    start = start_episode(task, objects, seed, episode, max(sizes), scene=scene, purpose="eval")
    world = start.world
    # a varied scene's frames reach the policy as a recorder's CompressedImage would
    compress = start.variation.compress if start.variation is not None else (lambda rgb: rgb)
    try:
        policy.reset()
        if hasattr(policy, "attach_sim"):
            policy.attach_sim(world, task, start)
        dt = world.timestep
        per_tick = max(1, int(round(1.0 / (rate * dt))))
        frame_every = max(1, int(round(1.0 / (VIDEO_FPS * dt))))
        success_time, steps, ticks, failed = None, 0, 0, False
        limit_steps = int(round(task.time_limit_s / dt))
        if video is not None:
            video.add_frame(world.render(VIDEO_CAMERA, video.tile, video.tile, noise=False)[0])
        if probe is not None:
            probe.start_episode()
        while steps < limit_steps and success_time is None and not failed:
            images = {c: compress(world.render(c, *map(int, policy.camera_shapes[c]))[0])
                      for c in policy.cameras}
            state = world.joint_positions()[joint_index]
            action = np.asarray(policy.act(images, state), dtype=np.float64)
            if action.shape != state.shape:
                raise UsageError(f"the policy returned an action of shape {action.shape}; the "
                                 f"sim expects {state.shape} (one value per joint)")
            if probe is not None or trace is not None:
                pose = privileged.current_pose(task, world, start.setup)
                explain = policy.explain() if hasattr(policy, "explain") else []
                error = probe.observe(pose, world.object, explain) if probe is not None else None
                if trace is not None:
                    trace.tick(episode, world.time, action, pose, explain, error)
            target = np.empty(len(JOINT_NAMES))
            target[joint_index] = state + np.nan_to_num(action)
            if ramp:
                previous = world.target()
                path = world.target_ramp(previous, world.set_target(target), per_tick)
            else:
                world.set_target(target)
            ticks += 1
            for i in range(per_tick):
                if ramp:
                    world.put_target(path[i])
                world.step(1)
                steps += 1
                if video is not None and steps % frame_every == 0:
                    tile = video.tile
                    video.add_frame(world.render(VIDEO_CAMERA, tile, tile, noise=False)[0])
                if steps % SUCCESS_CHECK_STEPS == 0 and task.success(world):
                    success_time = world.time
                    break
                if steps % SUCCESS_CHECK_STEPS == 0 and task.failed(world):
                    failed = True  # e.g. the object was dropped: it cannot succeed any more
                    break
                if steps >= limit_steps:
                    break
        if video is not None:
            video.end_episode(success_time is not None)
        if probe is not None:
            probe.end_episode()
        outcome = EpisodeOutcome(
            episode=episode, object=world.object.name, success=success_time is not None,
            time_to_success_s=None if success_time is None else round(success_time, 3),
            duration_s=round(world.time, 3), policy_steps=ticks,
            progress=round(task.progress(world), 4),
            failure=None if success_time is not None else task.failure(world))
        if trace is not None:
            trace.end(outcome)
        return outcome
    finally:
        world.close()


def evaluate(policy, task: str | Task, episodes: int = 10, seed: int = 0,
             objects: str | Sequence[str] | None = "train", video: str | Path | None = None,
             progress: ProgressFactory = null_progress, demos: str | Path | None = None,
             retrieval: bool = True, ramp: bool = True,
             trace: str | Path | None = None,
             stop: Callable[[Sequence[EpisodeOutcome]], bool] | None = None,
             scene: str = "clean") -> EvalResult:
    """Score ``policy`` (a PolicyLike, or "teacher"/"random") on ``episodes`` seeded episodes.

    With ``retrieval`` (and a policy that retrieves rows of a sim-recorded dataset: ``demos``, or
    the dataset its bundle records) the result carries the retrieval-quality diagnostic.
    ``trace``: a .jsonl file for the tick-by-tick trace (``sim.trace``), written at the end.
    ``stop(outcomes)``, asked after each episode, ends the run early when true (e.g. once the
    rest of the seeded episodes cannot change a pass/fail verdict); ``episodes`` in the result is
    then the number run, each episode the same as in a full run. ``scene``: clean (fixed lights
    and cameras, an empty table) or varied (``sim.variation``, drawn per episode from this run's
    seed on a stream no recording draws from).
    """
    if isinstance(policy, str):
        policy = reference_policy(policy)
    task = get_task(task) if isinstance(task, str) else task
    if episodes < 1:
        raise UsageError(f"`episodes` must be >= 1, got {episodes}")
    check_scene(scene)
    joint_index, rate = check_policy(policy)
    objs = select_objects(task.catalogue, objects, task.name)
    recorder = None
    if video is not None:
        from holodex_cli.sim.video import RolloutVideo

        recorder = RolloutVideo(video, tile=128, fps=VIDEO_FPS)
    probe = RetrievalProbe.for_policy(task, policy, demos) if retrieval else None
    tracer = EpisodeTrace(trace) if trace is not None else None
    outcomes: list[EpisodeOutcome] = []
    with progress(f"eval {task.name}", total=episodes, unit="ep") as bar:
        for ep in range(episodes):
            outcome = run_episode(policy, task, objs, seed, ep, joint_index, rate, recorder, probe,
                                  ramp=ramp, trace=tracer, scene=scene)
            outcomes.append(outcome)
            bar.advance(1, ok=sum(o.success for o in outcomes))
            if stop is not None and ep + 1 < episodes and stop(outcomes):
                break
    episodes = len(outcomes)
    k = sum(o.success for o in outcomes)
    times = [o.time_to_success_s for o in outcomes if o.success]
    video_path = str(recorder.write()) if recorder is not None else None
    trace_path = str(tracer.write()) if tracer is not None else None
    return EvalResult(
        task=task.name, policy=_describe(policy), seed=seed, objects=[o.name for o in objs],
        episodes=episodes, successes=k, success_rate=k / episodes, ci95=wilson_interval(k, episodes),
        time_to_success_s={"mean": round(statistics.fmean(times), 3) if times else None,
                           "median": round(statistics.median(times), 3) if times else None},
        rate_hz=rate, time_limit_s=task.time_limit_s, outcomes=outcomes,
        failures=failure_counts(outcomes), video=video_path, trace=trace_path,
        retrieval=probe.summary() if probe is not None else None,
        control="ramp" if ramp else "step", scene=scene)
