"""``holodex sim record`` / ``holodex sim eval``: the simulated Allegro rig (thin wrappers)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from holodex_cli.commands import _ui
from holodex_cli.commands._config import Saved, configurable, joined
from holodex_cli.sim.tasks import task_names

_TASKS = " | ".join(task_names())
_SCENE_HELP = ("clean (fixed lights and cameras, an empty table: the default, as every bundled "
               "sample and README figure) | varied (per episode from the seed: lights, table and "
               "wall textures, camera pose and field of view, distractors, sensor noise, JPEG).")


def _depth(value, cfg: dict) -> bool:
    """--depth records cam_1's depth (when cam_1 is recorded)."""
    return "cam_1" in (value or ())


# the sim recording's manifest ``config`` (RecordConfig) -> sim record's options
SAVED_RECORD = Saved(
    kind="sim-recording", command=("sim", "record"), section="config",
    fields={"task": "task", "episodes": "episodes", "seed": "seed", "objects": "objects",
            "image_size": "size", "cameras": ("cameras", joined), "depth_cameras": ("depth", _depth),
            "camera_hz": "camera-hz", "joint_state_hz": "joint-state-hz",
            "command_hz": "command-hz", "jpeg_quality": "jpeg-quality", "scene": "scene"},
    # sensor-noise settings only the library sets, at these values from the command line
    fixed={"camera_jitter_ms": 1.0, "drop_probability": 0.01, "min_duration_s": 0.0, "extra": {}},
    inputs_required=False)


# a task's named pose errors (``sim.privileged.pose_error``) in words: key -> (name, unit)
POSE_WORDS = {"position_mm": ("position", " mm"), "angle_deg": ("angle", "°"),
              "yaw_deg": ("yaw", "°"), "goal_deg": ("turn still to go", "°")}
UNITS = {"mm": " mm", "m": " m", "deg": "°", "rad": " rad", "s": " s"}


def pose_words(errors: dict) -> str:
    """{"position_mm": 12.3, "angle_deg": 4.0, "cost": 16.3} -> "position 12.3 mm, angle 4°"
    (``cost``, their sum that ranks the frames, is left to --json)."""
    parts = []
    for key, value in errors.items():
        if key == "cost":
            continue
        name, unit = POSE_WORDS.get(key) or (key, "")
        if key not in POSE_WORDS and "_" in key and key.rsplit("_", 1)[1] in UNITS:
            name, unit = key.rsplit("_", 1)[0], UNITS[key.rsplit("_", 1)[1]]
        parts.append(f"{name.replace('_', ' ')} {value:g}{unit}")
    return ", ".join(parts) or "-"


def failure_words(failures: dict) -> str:
    """{"timed out": 3, "wrong way": 2} -> "failures: timed out 3, wrong way 2"."""
    return "failures: " + ", ".join(f"{str(why).replace('_', ' ')} {n}" for why, n in failures.items())


def register(app: typer.Typer) -> None:
    sim = typer.Typer(name="sim", no_args_is_help=True,
                      help="Simulated Allegro hand rig (MuJoCo): record demos, score policies.")
    app.add_typer(sim, name="sim")

    @sim.command("record")
    @configurable(SAVED_RECORD)
    def record_command(
        task: str = typer.Option(..., "--task", help=f"Task name: {_TASKS}."),
        episodes: int = typer.Option(..., "--episodes", "-n", help="Number of teacher episodes."),
        seed: int = typer.Option(0, "--seed", help="Base seed; episode i uses (seed, i)."),
        out: Path = typer.Option(..., "--out", "-o", help="Directory to create (one MCAP per episode)."),
        size: int = typer.Option(128, "--size", help="Camera images are SIZE x SIZE."),
        objects: str = typer.Option("train", "--objects", help="train | unseen | all | name,name,..."),
        cameras: str = typer.Option("cam_1,cam_2,cam_3", "--cameras", help="Cameras to record."),
        depth: bool = typer.Option(True, "--depth/--no-depth", help="Record cam_1's aligned depth."),
        jpeg_quality: int = typer.Option(90, "--jpeg-quality", help="JPEG quality of colour images."),
        camera_hz: float = typer.Option(30.0, "--camera-hz", help="Frame rate of every camera (must divide the 500 Hz physics)."),
        joint_state_hz: float = typer.Option(100.0, "--joint-state-hz", help="Rate of /allegro_hand/joint_states (must divide 500 Hz)."),
        command_hz: float = typer.Option(50.0, "--command-hz", help="Rate of the teacher's commanded targets (must divide 500 Hz)."),
        scene: str = typer.Option("clean", "--scene", help=_SCENE_HELP + " Varied draws each episode's JPEG quality (55-90) in place of --jpeg-quality."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing DIR."),
        json_out: bool = typer.Option(False, "--json", help="Print the manifest as one JSON document."),
    ) -> None:
        """Record scripted-teacher demonstrations as rosbag2-style MCAP files."""
        from holodex_cli.sim.recorder import RecordConfig, record
        from holodex_cli.words import count

        cams = tuple(c.strip() for c in cameras.split(",") if c.strip())
        cfg = RecordConfig(task=task, episodes=episodes, seed=seed, objects=objects,
                           image_size=size, cameras=cams,
                           depth_cameras=("cam_1",) if depth and "cam_1" in cams else (),
                           jpeg_quality=jpeg_quality, camera_hz=camera_hz,
                           joint_state_hz=joint_state_hz, command_hz=command_hz, scene=scene)
        manifest = record(cfg, out, overwrite=overwrite, progress=_ui.rich_progress)
        if json_out:
            _ui.print_json(manifest)
            return
        failed = [e["episode"] for e in manifest["episodes"] if not e["success"]]
        _ui.result(f"recorded {count(manifest['num_episodes'], f'{task} episode')} -> {out} "
                 f"(teacher success {manifest['successes']}/{manifest['num_episodes']}"
                 + (f"; failed, kept and marked: {failed}" if failed else "") + ")")

    @sim.command("eval")
    @configurable()
    def eval_command(
        policy: str = typer.Argument(..., help="Policy bundle directory, a LeRobot ACT / Diffusion Policy folder "
                                     "(holodex train-policy, or lerobot-train on an exported dataset), or a reference: 'teacher' "
                                     "(privileged), 'random', 'replay' (a demo played back blind) "
                                     "'state-nn' (VINN on the joint state) or 'pose-nn' (VINN "
                                     "retrieving by the object's true pose: a perfect encoder); "
                                     "the last three need --demos."),
        task: Optional[str] = typer.Option(None, "--task", help=f"Task name: {_TASKS} (default: the task the policy's or --demos' dataset was recorded on)."),
        episodes: int = typer.Option(10, "--episodes", "-n", help="Number of episodes."),
        seed: int = typer.Option(1000, "--seed", help="Base seed (use one not used for recording)."),
        objects: str = typer.Option("train", "--objects", help="train | unseen | all | name,name,..."),
        demos: Optional[Path] = typer.Option(None, "--demos", help="Ingested dataset of the training "
                                             "demos (for the replay, state-nn and pose-nn references)."),
        video: Optional[Path] = typer.Option(None, "--video", help="Write an MP4 grid of the rollouts."),
        trace: Optional[Path] = typer.Option(None, "--trace", help="Write a tick-by-tick trace (.jsonl): the object's privileged pose, the neighbour acted on, its pose error, the action."),
        ramp_targets: bool = typer.Option(True, "--ramp-targets/--step-targets", help="Move the PD target linearly over each control tick (default), or step it once per tick."),
        scene: str = typer.Option("clean", "--scene", help=_SCENE_HELP + " The evaluation draws its own scenes, never a recording's."),
        json_out: bool = typer.Option(False, "--json", help="Print the result as one JSON document."),
    ) -> None:
        """Score a policy in closed loop: success rate (95% Wilson interval), time to success."""
        from holodex_cli.sim.evaluate import evaluate
        from holodex_cli.sim.references import REFERENCE_NAMES, reference_policy

        peer, demos_of = False, demos  # peer: a LeRobot folder, no retrieval diagnostic
        if policy in REFERENCE_NAMES:
            loaded = reference_policy(policy, demos=demos)
            label = policy if demos is None else f"{policy}:{demos}"
        else:
            from holodex_cli.errors import InputError, UsageError

            if not Path(policy).exists():
                raise InputError("no such policy bundle (or use a reference: "
                                 f"{', '.join(REFERENCE_NAMES)})", path=policy)
            if demos is not None:
                raise UsageError("--demos is only for the replay, state-nn and pose-nn references; a "
                                 "policy bundle carries its own demos")
            from holodex_cli.peers.policy import LeRobotPolicy, is_lerobot_policy_dir

            if is_lerobot_policy_dir(policy):  # LeRobot's ACT / Diffusion Policy (train-policy)
                loaded, peer = LeRobotPolicy(policy), True
                demos_of = loaded.dataset_path
            else:
                from holodex_cli.runtime import Policy

                loaded = Policy.load(policy)
            label = str(policy)
        if task is None:
            from holodex_cli.errors import UsageError
            from holodex_cli.sim.evaluate import recorded_task

            task = recorded_task(loaded, demos_of)
            if task is None:
                raise UsageError("give --task: the policy does not name a sim-recorded dataset")
        result = evaluate(loaded, task, episodes=episodes, seed=seed, objects=objects,
                          video=video, progress=_ui.rich_progress, demos=demos,
                          ramp=ramp_targets, trace=trace, scene=scene,
                          retrieval=not peer)
        result.policy = label
        if json_out:
            _ui.print_json(result.to_dict())
            return
        lo, hi = result.ci95
        tts = result.time_to_success_s
        _ui.result(f"{result.policy} on {result.task} ({', '.join(result.objects)}): "
                   f"{result.successes}/{result.episodes} = {result.success_rate:.0%} "
                   f"(95% CI {lo:.0%}-{hi:.0%})"
                   + (f"; time to success mean {tts['mean']:.1f} s, median {tts['median']:.1f} s"
                      if tts["mean"] is not None else ""))
        if result.retrieval:
            r = result.retrieval
            _ui.result("retrieval (privileged object-pose error of the acted-on demo frame, median "
                       f"over episodes): first tick {pose_words(r['policy']['first_tick'])}; mean "
                       f"{pose_words(r['policy']['mean'])}; best frame in the index: first tick "
                       f"{pose_words(r['best_demo']['first_tick'])}")
        if result.failures:
            _ui.result(failure_words(result.failures))
        for o in result.outcomes:
            status = f"success at {o.time_to_success_s:.1f} s" if o.success else \
                f"{o.failure or 'failed'} at {o.duration_s:.1f} s (progress {o.progress:.0%})"
            _ui.info(f"  episode {o.episode} ({o.object}): {status}")
        if result.video:
            _ui.info(f"video: {result.video}")
        if result.trace:
            _ui.info(f"trace: {result.trace}")
