"""``holodex sim record`` / ``holodex sim eval``: the simulated Allegro rig (thin wrappers)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from holodex_cli.commands import _ui
from holodex_cli.commands._config import Saved, configurable, joined
from holodex_cli.sim.tasks import task_names

_TASKS = " | ".join(task_names())


def _depth(value, cfg: dict) -> bool:
    """--depth records cam_1's depth (when cam_1 is recorded)."""
    return "cam_1" in (value or ())


# the sim recording's manifest ``config`` (RecordConfig) -> sim record's options
SAVED_RECORD = Saved(
    kind="sim-recording", command=("sim", "record"), section="config",
    fields={"task": "task", "episodes": "episodes", "seed": "seed", "objects": "objects",
            "image_size": "size", "cameras": ("cameras", joined), "depth_cameras": ("depth", _depth),
            "camera_hz": "camera-hz", "joint_state_hz": "joint-state-hz",
            "command_hz": "command-hz", "jpeg_quality": "jpeg-quality"},
    # sensor-noise settings only the library sets, at these values from the command line
    fixed={"camera_jitter_ms": 1.0, "drop_probability": 0.01, "min_duration_s": 0.0, "extra": {}},
    inputs_required=False)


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
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing DIR."),
        json_out: bool = typer.Option(False, "--json", help="Print the manifest as one JSON document."),
    ) -> None:
        """Record scripted-teacher demonstrations as rosbag2-style MCAP files."""
        from holodex_cli.sim.recorder import RecordConfig, record

        cams = tuple(c.strip() for c in cameras.split(",") if c.strip())
        cfg = RecordConfig(task=task, episodes=episodes, seed=seed, objects=objects,
                           image_size=size, cameras=cams,
                           depth_cameras=("cam_1",) if depth and "cam_1" in cams else (),
                           jpeg_quality=jpeg_quality, camera_hz=camera_hz,
                           joint_state_hz=joint_state_hz, command_hz=command_hz)
        manifest = record(cfg, out, overwrite=overwrite, progress=_ui.rich_progress)
        if json_out:
            _ui.print_json(manifest)
            return
        failed = [e["episode"] for e in manifest["episodes"] if not e["success"]]
        _ui.info(f"recorded {manifest['num_episodes']} {task} episode(s) -> {out} "
                 f"(teacher success {manifest['successes']}/{manifest['num_episodes']}"
                 + (f"; failed, kept and marked: {failed}" if failed else "") + ")")

    @sim.command("eval")
    @configurable()
    def eval_command(
        policy: str = typer.Argument(..., help="Policy bundle directory, or a reference: 'teacher' "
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
        json_out: bool = typer.Option(False, "--json", help="Print the result as one JSON document."),
    ) -> None:
        """Score a policy in closed loop: success rate (95% Wilson interval), time to success."""
        from holodex_cli.sim.evaluate import evaluate
        from holodex_cli.sim.references import REFERENCE_NAMES, reference_policy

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
            from holodex_cli.runtime import Policy

            loaded = Policy.load(policy)
            label = str(policy)
        if task is None:
            from holodex_cli.errors import UsageError
            from holodex_cli.sim.evaluate import recorded_task

            task = recorded_task(loaded, demos)
            if task is None:
                raise UsageError("give --task: the policy does not name a sim-recorded dataset")
        result = evaluate(loaded, task, episodes=episodes, seed=seed, objects=objects,
                          video=video, progress=_ui.rich_progress, demos=demos,
                          ramp=ramp_targets, trace=trace)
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
                       f"over episodes): first tick {r['policy']['first_tick']}, mean "
                       f"{r['policy']['mean']}; best frame in the index: first tick "
                       f"{r['best_demo']['first_tick']}")
        if result.failures:
            _ui.result("failures: " + ", ".join(f"{n} {why}" for why, n in result.failures.items()))
        for o in result.outcomes:
            status = f"success at {o.time_to_success_s:.1f} s" if o.success else \
                f"{o.failure or 'failed'} at {o.duration_s:.1f} s (progress {o.progress:.0%})"
            _ui.info(f"  episode {o.episode} ({o.object}): {status}")
        if result.video:
            _ui.info(f"video: {result.video}")
        if result.trace:
            _ui.info(f"trace: {result.trace}")
