"""``holodex ablate``: which representation, which policy, how many demos, on your own data."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from holodex_cli.commands._config import Saved, configurable, joined, negated, provenance_inputs, whole
from holodex_cli.models.ssl import method_names
from holodex_cli.vinn_core.options import VinnOptions as _V  # stdlib only: the defaults


def _head_dim(value: dict, cfg: dict):
    """{algo: {"proj_hidden_dim": D, ...}} (from --head-dim D) -> D."""
    dims = {v for opts in (value or {}).values() for v in opts.values()}
    if len(dims) > 1:
        raise ValueError(f"method_options {value} do not come from one --head-dim")
    return dims.pop() if dims else None


def _inputs(manifest: dict) -> list[tuple[str, str, None]]:
    if manifest.get("merged_from"):
        return [(f"shard_{i}", p, None) for i, p in enumerate(manifest["merged_from"])]
    return provenance_inputs(manifest, ("dataset", None))


def _rerun_options(manifest: dict) -> tuple[str, ...]:
    """A merged sweep is merged again; a shard (not in the config: read from the recorded command
    line) is rerun as the same shard."""
    import shlex

    if manifest.get("merged_from"):
        return ("--merge",)
    executor = _executor_options(manifest.get("executor"))
    try:
        words = shlex.split(str((manifest.get("provenance") or {}).get("command") or ""))
    except ValueError:
        return executor
    for i, w in enumerate(words):
        if w == "--shard" and i + 1 < len(words):
            return ("--shard", words[i + 1])
        if w.startswith("--shard="):
            return ("--shard", w.split("=", 1)[1])
    return executor


def _executor_options(saved: dict | None) -> tuple[str, ...]:
    """The manifest's ``executor`` settings (ExecutorConfig: its fields are these options) ->
    the options that differ from the defaults, so a rerun runs where the sweep ran."""
    import dataclasses

    from holodex_cli.ablation.executors.settings import ExecutorConfig

    if not saved or saved.get("executor", "local") == "local":
        return ()
    default, out = ExecutorConfig(), []
    for f in dataclasses.fields(ExecutorConfig):
        value = saved.get(f.name, getattr(default, f.name))
        if value == getattr(default, f.name) or value is None:
            continue
        flag = "--" + f.name.replace("_", "-")
        if isinstance(value, dict):  # slurm_param: KEY=VALUE, or a bare KEY for a flag
            out += [a for k, v in value.items() for a in (flag, k if v is True else f"{k}={v}")]
        else:
            out += [flag, str(value)]
    return tuple(out)


def _stepped(value, section) -> bool | None:
    """sim_control "step" -> --step-targets."""
    return None if value is None else value == "step"


# the sweep manifest's ``config`` (SweepConfig, resolved) -> ablate's options
SAVED = Saved(
    kind="sweep", command=("ablate",), section="config",
    fields={"algos": ("algos", joined), "policies": ("policies", joined), "demos": ("demos", joined),
            "seeds": "seeds", "seed": "seed", "k": ("k", joined), "policy_k": "policy-k",
            "weighting": "weighting", "buffer": "buffer", "min_step": "min-step", "temperature": "temperature",
            "target": "target", "sim_control": ("step-targets", _stepped),
            "offline_mode": "offline-mode", "val_episodes": "val-episodes", "cameras": "camera",
            "backbone": "backbone", "image_size": "image-size", "encoder_steps": "steps",
            "encoder_epochs": ("epochs", whole), "encoder_batch_size": "batch-size",
            "encoder_options.augment": "augment", "encoder_options.input_stage": "input-stage",
            "method_options": ("head-dim", _head_dim), "bc_steps": "bc-steps",
            "bc_epochs": "bc-epochs", "bc_batch_size": "bc-batch-size", "bc_lr": "bc-lr",
            "bc_use_state": "bc-state", "peer_steps": "peer-steps", "peer_batch_size": "peer-batch-size",
            "sim_task": "sim-task", "sim_episodes": "sim-episodes",
            "sim_unseen": ("no-unseen", negated), "keep_policies": "keep-policies",
            "device": "device"},
    # settings only the library sets, at these values from the command line
    fixed={"sim_mode": "current", "neighbour_queries": 4},
    inputs=_inputs, rerun_options=_rerun_options,
    deterministic=False)  # every cell records its evaluation time (eval_s)


def register(app: typer.Typer) -> None:
    @app.command("ablate")
    @configurable(SAVED)
    def ablate(
        paths: List[Path] = typer.Argument(..., help="DATASET (from ingest); with --merge: the shard sweep directories to combine."),
        out: Path = typer.Option(..., "--out", help="Sweep directory (created, or resumed when it exists)."),
        algos: str = typer.Option(",".join(method_names()), "--algos", help=f"Self-supervised encoders to compare ({', '.join(method_names())}); random (the untrained encoder) is scored for every seed anyway, naming it also saves it in OUT/encoders/."),
        policies: str = typer.Option("vinn,bc,bc-rep", "--policies", help="Policies: vinn, bc (end to end), bc-rep (head on the frozen encoder); and LeRobot's act and diffusion (the lerobot extra; train-policy's defaults, --peer-steps)."),
        demos: str = typer.Option("1,2,5,10,all", "--demos", help="Dataset sizes in demos ('all' = every training episode)."),
        seeds: int = typer.Option(3, "--seeds", help="Number of seeds (seed values --seed, --seed+1, ...): split, subsets, training."),
        seed: int = typer.Option(0, "--seed", help="First seed value."),
        k: str = typer.Option("1,3,5,10,20", "--k", help="VINN neighbour counts scored offline (one search for all)."),
        policy_k: Optional[int] = typer.Option(None, "--policy-k", help="k of the VINN policy in tables and the sim (default 1, or the smallest in --k)."),
        val_episodes: Optional[int] = typer.Option(None, "--val-episodes", help="Held-out episodes per seed (default 20%, at least 1)."),
        camera: Optional[List[str]] = typer.Option(None, "--camera", help="Camera(s), repeatable (default: all of the dataset's)."),
        backbone: str = typer.Option("small-spatial", "--backbone", help="Backbone of every encoder and of BC: small-spatial (default), small, resnet18, resnet34, resnet50."),
        image_size: int = typer.Option(64, "--image-size", help="Model input size, pixels."),
        steps: Optional[int] = typer.Option(300, "--steps", help="Encoder training steps."),
        epochs: Optional[int] = typer.Option(None, "--epochs", help="Encoder training epochs (instead of --steps)."),
        batch_size: int = typer.Option(32, "--batch-size", help="Encoder training batch size."),
        augment: Optional[str] = typer.Option(None, "--augment", help="Encoder augmentation preset, as train-encoder's: holodex (default, no crop), vinn (adds a random resized crop: better on spin-like tasks) or vinn-shuffle."),
        input_stage: Optional[str] = typer.Option(None, "--input-stage", help="Encoder input stage, as train-encoder's: rgb (default), standardize or gray; the random-init reference uses the same."),
        head_dim: Optional[int] = typer.Option(None, "--head-dim", help="Width of every SSL projector/predictor (default: the papers' 4096-8192; smaller is much faster on a CPU)."),
        bc_steps: int = typer.Option(300, "--bc-steps", help="BC / BC-Rep head training steps."),
        bc_epochs: Optional[float] = typer.Option(None, "--bc-epochs", help="BC training epochs over its subset (instead of --bc-steps)."),
        bc_batch_size: int = typer.Option(32, "--bc-batch-size", help="BC batch size."),
        bc_lr: float = typer.Option(3e-4, "--bc-lr", help="BC learning rate (AdamW)."),
        peer_steps: int = typer.Option(2000, "--peer-steps", help="ACT / Diffusion Policy training steps per cell (as train-policy --steps)."),
        peer_batch_size: int = typer.Option(8, "--peer-batch-size", help="ACT / Diffusion Policy frames per step."),
        bc_state: bool = typer.Option(False, "--bc-state", help="Also feed the joint state to the BC head."),
        weighting: Optional[str] = typer.Option(None, "--weighting", help=f"VINN weighting: nearest, softmax or uniform (default {_V.weighting})."),
        temperature: Optional[float] = typer.Option(None, "--temperature", help=f"VINN softmax temperature (default {_V.temperature})."),
        buffer: Optional[int] = typer.Option(None, "--buffer", help=f"Recency buffer of the VINN policy scored in the sim (default {_V.buffer}; Holo-Dex used 10; 0 = off)."),
        min_step: Optional[float] = typer.Option(None, "--min-step", help=f"Movable-frame filter and dynamic k of the VINN policy scored in the sim (L2 over the state; default {_V.min_step}; 0 = off)."),
        target: Optional[str] = typer.Option(None, "--target", help=f"What s[t*+k] of the VINN policy scored in the sim is: command, state or auto (default {_V.target}: the commanded joint target where the dataset has one)."),
        step_targets: bool = typer.Option(False, "--step-targets", help="Score in the sim with the PD target stepped once per tick, not moved linearly over it (sim eval --step-targets)."),
        offline_mode: str = typer.Option("relative", "--offline-mode", help="Offline VINN prediction: relative (neighbours' own actions, VINN's protocol) or current (sum w s[t*+k] - s_t)."),
        sim_task: Optional[str] = typer.Option(None, "--sim-task", help="Score policies in closed loop on this sim task (default: the task the dataset was recorded from)."),
        sim_episodes: int = typer.Option(10, "--sim-episodes", help="Closed-loop episodes per policy and object set (0: no sim)."),
        no_unseen: bool = typer.Option(False, "--no-unseen", help="Score on the training objects only."),
        shard: Optional[str] = typer.Option(None, "--shard", help="Run only slice i/n (0-based, e.g. $SLURM_ARRAY_TASK_ID/8); merge with --merge."),
        executor: str = typer.Option("local", "--executor", help="Where the sweep runs: local (this process), submitit (SLURM, or local processes with --submitit-cluster local) or ray; see docs/cluster.md."),
        jobs: int = typer.Option(1, "--jobs", help="Jobs (submitit, ray): job i runs slice i/N of the groups into OUT; they resume each other."),
        retries: int = typer.Option(1, "--retries", help="Times a failed or killed job is submitted again (it resumes its finished cells)."),
        job_cpus: Optional[int] = typer.Option(None, "--job-cpus", "--slurm-cpus-per-job", help="CPUs, and torch/FAISS threads, per job (default: an equal share of this machine's; on SLURM the job's cpus-per-task)."),
        job_gpus: int = typer.Option(0, "--job-gpus", "--slurm-gpus-per-job", help="GPUs per job (SLURM's --gpus-per-node; Ray's num_gpus); --device cuda needs >= 1."),
        submitit_cluster: str = typer.Option("auto", "--submitit-cluster", help="auto (SLURM where srun exists), slurm, or local (the same jobs as processes here)."),
        slurm_partition: Optional[str] = typer.Option(None, "--slurm-partition", help="SLURM partition of the jobs."),
        slurm_time: Optional[str] = typer.Option(None, "--slurm-time", help="Time limit of each job: minutes or HH:MM:SS (default 24:00:00; a retry resumes where it stopped)."),
        slurm_mem: Optional[str] = typer.Option(None, "--slurm-mem", help="Memory per job, as sbatch --mem (e.g. 32G)."),
        slurm_param: Optional[List[str]] = typer.Option(None, "--slurm-param", help="More sbatch options, KEY=VALUE (repeatable; e.g. account=mylab, qos=high)."),
        ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster to run on (e.g. auto, ray://head:10001; default: start a local Ray)."),
        keep_policies: bool = typer.Option(False, "--keep-policies", help="Keep every cell's policy bundle in SWEEP/policies/ (for holodex act / sim eval)."),
        device: str = typer.Option("cpu", "--device", help="Torch device: cpu, cuda, mps, auto."),
        merge: bool = typer.Option(False, "--merge", help="Combine the shard directories given as PATHS into --out."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Start the sweep again (or replace a merged one)."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as one JSON document."),
    ) -> None:
        """Train one encoder per algorithm and seed, then score VINN, BC and BC-Rep for every dataset size and k; resumable and shardable."""
        from holodex_cli.commands import _ui
        from holodex_cli.errors import UsageError
        from holodex_cli.words import count

        if merge:
            from holodex_cli.ablation import merge_sweeps

            summary = merge_sweeps(paths, out, overwrite=overwrite)
            if as_json:
                _ui.print_json(summary)
            else:
                _ui.result(f"merged {count(len(paths), 'sweep')} into {out}: "
                           f"{count(summary['cells'], 'cell')}; next: holodex report {out} --out REPORT")
            return
        if len(paths) != 1:
            raise UsageError("give exactly one DATASET (or --merge with shard directories)")
        from holodex_cli.ablation import SweepConfig
        from holodex_cli.ablation.config import (head_options, parse_algos, parse_demos, parse_ks,
                                                 parse_policies, parse_shard)
        from holodex_cli.ablation.executors import ExecutorConfig, run_ablation

        if epochs is not None:
            steps = None
        algo_list = parse_algos(algos)
        given = {"weighting": weighting, "temperature": temperature, "buffer": buffer, "min_step": min_step,
                 "target": target}
        rule = {name: value for name, value in given.items() if value is not None}  # else VinnOptions'
        cfg = SweepConfig(
            algos=algo_list, policies=parse_policies(policies), demos=parse_demos(demos),
            seeds=seeds, seed=seed, k=parse_ks(k), policy_k=policy_k, offline_mode=offline_mode,
            val_episodes=val_episodes, **rule,
            cameras=list(camera) if camera else None, backbone=backbone, image_size=image_size,
            encoder_steps=steps, encoder_epochs=epochs, encoder_batch_size=batch_size,
            encoder_options={k: v for k, v in (("augment", augment), ("input_stage", input_stage)) if v},
            method_options=head_options(algo_list, head_dim) if head_dim else {},
            bc_steps=bc_steps, bc_epochs=bc_epochs, bc_batch_size=bc_batch_size, bc_lr=bc_lr,
            bc_use_state=bc_state, peer_steps=peer_steps, peer_batch_size=peer_batch_size,
            sim_task=sim_task, sim_episodes=sim_episodes,
            sim_unseen=not no_unseen, sim_control="step" if step_targets else "ramp",
            keep_policies=keep_policies, device=device)
        runs_on = ExecutorConfig.from_options(
            executor=executor, jobs=jobs, retries=retries, job_cpus=job_cpus, job_gpus=job_gpus,
            submitit_cluster=submitit_cluster, slurm_partition=slurm_partition, slurm_time=slurm_time,
            slurm_mem=slurm_mem, slurm_param=slurm_param, ray_address=ray_address)
        summary = run_ablation(paths[0], out, cfg, runs_on, shard=parse_shard(shard), overwrite=overwrite,
                               progress=_ui.rich_progress)
        if as_json:
            _ui.print_json(summary)
            return
        c = summary["counters"]
        where = f" (shard {summary['shard']})" if summary["shard"] else (
            f" ({count(len(summary['jobs']), 'job')} on {executor})" if "jobs" in summary else "")
        _ui.result(f"{out}{where}: {count(summary['cells_computed'], 'cell')} computed, "
                   f"{summary['cells_skipped']} already done; "
                   f"{count(c['encoder_trainings'], 'encoder training')}, "
                   f"{count(c['embedding_passes'], 'embedding pass')}, "
                   f"{count(c['bc_trainings'], 'BC training')}, "
                   f"{count(c['sim_evaluations'], 'sim evaluation')} in {summary['wall_s']:.0f} s")
        _ui.info(summary["sim"]["note"])
        _ui.result(f"results: {summary['results']}; next: holodex report {out} --out REPORT")
