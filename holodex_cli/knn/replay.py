"""``act``: replay a dataset's episodes through a policy bundle, frame by frame, like a robot would.

Every frame goes through ``Policy.act`` (images at the dataset's stored size, the dataset's
state as the current state), with ``reset()`` at each episode start. When the frames are the
ones the bundle was built from (same dataset manifest sha256, episode indexed), a
self-retrieval check runs beside it with a pure-image, single-nearest variant of the policy:

- the query's distance to its own stored embedding is ~0 (``tolerance``: float noise from
  batch-1 vs batched convolutions), and
- the nearest neighbour is the frame itself, and its action is exactly
  ``target_{t+k} - s_t`` computed from the *dataset* (so the bundle's tables are checked too),
  where ``target`` is what the bundle moves towards (``VinnOptions.target``): the dataset's
  commanded joint targets (``command``, and ``auto`` where the dataset recorded a command topic)
  or its measured states (``state``).

A nearest neighbour that is another frame at the same distance (a duplicate image) is counted
as a tie, not a failure. With an int8 encoder (``precision="int8"``) the check is the one its
export passed (``holodex_cli.bundle.format``): each embedding within ``INT8_MAX_REL_ERROR`` of the
stored one, and at most ``1 - INT8_MIN_AGREEMENT`` of the frames finding another nearest row.

Frames of the same dataset whose episodes are *not* in the bundle's index (its ``dataset_row``
table says which are) are held out: for them the held-out action error is reported, z-scored
per joint by the std of the indexed frames' actions ``s_{t+k} - s_t`` (the report's measure,
``holodex_cli.vinn_core.metrics``: the mean-action predictor scores about 1.0), both for the
actions as replayed (the bundle's options) and with the report's offline protocol (the
neighbours' own actions ``s[t*+k] - s[t*]``, no recency buffer, state term or ``min_step``), beside the
mean-action predictor's.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from holodex_cli.artifacts import MANIFEST, atomic_file, sha256_file
from holodex_cli.bundle.format import INT8_MAX_REL_ERROR, INT8_MIN_AGREEMENT
from holodex_cli.errors import HolodexError, UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.progress import ProgressFactory, null_progress

SELF_TOLERANCE = 1e-4  # relative to the stored embedding's norm (plus 1e-6 absolute)
# the ablation's `offline_mode` default: the neighbours' own actions s[t*+k] - s[t*]
REPORT_MODE = "relative"


@dataclass
class ReplayResult:
    episode: np.ndarray  # (N,) int
    frame: np.ndarray  # (N,) int
    dataset_row: np.ndarray  # (N,) int
    actions: np.ndarray  # (N, D) float64
    nearest_row: np.ndarray  # (N,) index row of the first neighbour behind each action
    nearest_distance: np.ndarray  # (N,) its distance
    joint_names: list[str]
    options: dict[str, Any]
    self_check: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)
    held_out: dict[str, Any] | None = None  # action error on frames of episodes not indexed

    def summary(self) -> dict[str, Any]:
        return {"frames": int(len(self.frame)), "episodes": sorted({int(e) for e in self.episode}),
                "options": self.options, "self_retrieval": self.self_check,
                "held_out": self.held_out, "notes": self.notes,
                "action_abs_mean": float(np.abs(self.actions).mean()) if len(self.actions) else None}


def _index_rows_for(policy, dataset: Dataset) -> np.ndarray | None:
    """Dataset row -> index row when the bundle was built from this dataset, else None."""
    src = policy.bundle.manifest.get("source", {}).get("dataset", {})
    if src.get("manifest_sha256") != sha256_file(dataset.path / MANIFEST):
        return None
    lookup = np.full(dataset.num_frames, -1, dtype=np.int64)
    lookup[policy.tables["dataset_row"]] = np.arange(policy.num_rows)
    return lookup


def replay(policy_path: str | Path, dataset_path: str | Path, episodes: Iterable[int] | None = None,
           overrides: dict[str, Any] | None = None, *, check: bool = True,
           progress: ProgressFactory = null_progress) -> ReplayResult:
    from holodex_cli.runtime import Policy

    try:
        policy = Policy.load(policy_path, **(overrides or {}))
    except HolodexError:
        raise
    except ValueError as e:  # a bad override: the user's option
        raise UsageError(str(e)) from None
    if Path(dataset_path).is_file():
        raise UsageError("act replays a dataset directory; turn the recording into one with "
                         "`holodex ingest` first", path=dataset_path)
    dataset = Dataset.open(dataset_path)
    if dataset.joint_names != policy.joint_names:
        raise UsageError(f"the dataset's joints ({len(dataset.joint_names)}) differ from the policy's "
                         f"({len(policy.joint_names)}); replay the dataset the bundle was made for",
                         path=dataset.path)
    for cam in policy.cameras:
        shape = dataset.image_shape(cam)[:2]  # UsageError when the camera is missing
        if shape not in (policy.stored_shapes[cam], policy.camera_shapes[cam]):
            raise UsageError(f"camera {cam}: dataset frames are {shape}, the policy takes "
                             f"{policy.camera_shapes[cam]} (raw) or {policy.stored_shapes[cam]} (stored)",
                             path=dataset.path)
    eps = [e.index for e in dataset.episodes] if episodes is None else list(episodes)
    rows = dataset.rows(eps)
    is_vinn = policy.policy_type == "vinn"  # other types (bc) have no stored frames to find
    lookup = _index_rows_for(policy, dataset) if is_vinn else None
    notes = []
    if not is_vinn:
        notes.append(f"a {policy.policy_type} policy stores no frames: no self-retrieval check "
                     f"and no held-out split to score")
    elif lookup is None:
        notes.append("frames are not from the dataset this bundle was built from: no self-retrieval "
                     "check and no held-out action error")
    probe = policy.variant(k=1, weighting="nearest", buffer=0, state_weight=0.0, mode="current",
                           min_step=0.0) \
        if lookup is not None and check else None
    precision = getattr(getattr(policy, "runtime", None), "precision", "float32")
    int8 = precision == "int8"
    tolerance = INT8_MAX_REL_ERROR if int8 else SELF_TOLERANCE
    k_ahead = policy.vinn_options.k_ahead if is_vinn else None
    expected_next = np.asarray(dataset.next_indices(k_ahead)) if lookup is not None else None
    target_table = _target_table(policy, dataset) if probe is not None else None
    held = lookup[rows] < 0 if lookup is not None else np.zeros(len(rows), bool)
    # the report's protocol: the bundle's k and weighting over plain image neighbours, scored by
    # the one function the ablation scores with (metrics.neighbour_mse)
    protocol = (policy.variant(buffer=0, state_weight=0.0, min_step=0.0, follow=0)
                if held.any() else None)

    n, d = len(rows), len(policy.joint_names)
    actions = np.zeros((n, d), dtype=np.float64)
    k_protocol = policy.vinn_options.k if protocol is not None else 0
    protocol_rows = np.full((int(held.sum()), k_protocol), -1, dtype=np.int64)
    protocol_dist = np.full((int(held.sum()), k_protocol), np.inf)
    held_at = np.cumsum(held) - 1  # position of each held-out frame among them
    nearest_row = np.full(n, -1, dtype=np.int64)
    nearest_d = np.full(n, np.nan)
    chk = {"frames_checked": 0, "self_hits": 0, "duplicate_ties": 0, "misses": 0,
           "action_mismatches": 0, "max_self_distance": 0.0, "not_in_index": 0}
    images = {cam: dataset.images(cam) for cam in policy.cameras}
    states, ep_of = dataset.states, dataset.episode_index
    starts = {e.index: e.start for e in dataset.episodes}
    prev_ep = None
    with progress("replaying frames", total=n, unit="frames") as task:
        for i, r in enumerate(rows):
            ep = int(ep_of[r])
            if ep != prev_ep:
                policy.reset()
                prev_ep = ep
            state = policy.check_state(states[r])
            emb = policy.embed({cam: images[cam][r] for cam in policy.cameras})
            actions[i] = policy.act_on_embedding(emb, state)
            why = policy.explain()
            if why and "row" in why[0]:
                nearest_row[i], nearest_d[i] = why[0]["row"], why[0]["distance"]
            if probe is not None:
                _check_frame(probe, emb, state, int(lookup[r]), target_table, int(expected_next[r]),
                             chk, tolerance)
            if protocol is not None and held[i]:
                nb = protocol.neighbours(emb, state)
                m = len(nb.ids)
                protocol_rows[held_at[i], :m] = policy.tables["dataset_row"][nb.ids]
                protocol_dist[held_at[i], :m] = nb.distances
            task.advance(1)
    self_check = None
    if probe is not None and chk["frames_checked"] == 0:
        notes.append("none of these frames are in the index: no self-retrieval check")
    elif probe is not None:
        chk["tolerance"] = tolerance
        chk["k_ahead"] = int(k_ahead)
        chk["precision"] = precision
        chk["target"] = policy.target_source
        allowed = int((1 - INT8_MIN_AGREEMENT) * chk["frames_checked"]) if int8 else 0
        chk["passed"] = chk["misses"] <= allowed and chk["action_mismatches"] == 0
        self_check = chk
    episode = np.asarray(ep_of[rows], dtype=np.int64)
    frame = rows - np.array([starts[int(e)] for e in episode], dtype=np.int64)
    held_out = None
    if protocol is not None:
        held_out = _held_out_error(policy, states, expected_next, rows[held], episode[held],
                                   actions[held], protocol_rows, protocol_dist, int(k_ahead),
                                   _target_table(policy, dataset), dataset)
    elif lookup is not None:
        notes.append("every replayed episode is in the bundle's index: no held-out action error "
                     "(replay episodes it was not built from, e.g. build-index's `episodes`)")
    return ReplayResult(episode, frame, rows.astype(np.int64), actions, nearest_row, nearest_d,
                        list(policy.joint_names), policy.options(), self_check, notes, held_out)


HELD_OUT_MEASURE = ("action MSE on frames of episodes not in the bundle's index, z-scored per joint "
                    "by the std of the indexed frames' actions s[t+k]-s[t] (the report's measure: "
                    "the mean-action predictor scores about 1.0)")


def _held_out_error(policy, states, expected_next: np.ndarray, rows: np.ndarray,
                    episodes: np.ndarray, replayed: np.ndarray, neighbours: np.ndarray,
                    distances: np.ndarray, k_ahead: int, targets: np.ndarray,
                    dataset: Dataset) -> dict[str, Any]:
    """Held-out action error of the report's protocol (the function the ablation scores its cells
    with, so act, report and quickstart print the same figure), with the mean-action predictor's,
    on the same targets and scale; and of the actions as replayed, against what the bundle acts on
    (``targets``: the dataset's commanded joint targets for a bundle acting on commands)."""
    from holodex_cli.vinn_core.metrics import (ActionScale, mean_action_mse, neighbour_mse,
                                               one_second_error, random_pick_mse, zscored_mse)

    states = np.asarray(states, dtype=np.float64)
    indexed = np.asarray(policy.tables["dataset_row"], dtype=np.int64)
    train_actions = states[expected_next[indexed]] - states[indexed]
    target = states[expected_next[rows]] - states[rows]
    scale = ActionScale.from_actions(train_actions)
    opts = policy.vinn_options
    k = int(neighbours.shape[1])
    protocol = neighbour_mse(neighbours, distances, rows, states, expected_next, [k], scale,
                             weighting=opts.weighting, temperature=opts.temperature,
                             mode=REPORT_MODE)[k]
    targets = np.asarray(targets, dtype=np.float64)
    replayed_scale = ActionScale.from_actions(targets[expected_next[indexed]] - states[indexed])
    return {"measure": HELD_OUT_MEASURE, "frames": int(len(rows)),
            "episodes": sorted({int(e) for e in episodes}), "k_ahead": k_ahead,
            "mse_report_protocol": protocol,
            "report_protocol": {"k": k, "weighting": opts.weighting, "mode": REPORT_MODE,
                                "target": "state"},
            "mean_action_mse": mean_action_mse(train_actions, target, scale),
            "random_pick_mse": random_pick_mse(train_actions, target, scale),
            "one_second": one_second_error(dataset, neighbours[:, 0], rows, indexed),
            "mse_as_replayed": zscored_mse(replayed, targets[expected_next[rows]] - states[rows],
                                           replayed_scale),
            "replayed_mode": opts.mode, "replayed_target": policy.target_source}


def _target_table(policy, dataset: Dataset) -> np.ndarray:
    """The dataset's own table of what the bundle's actions move towards: its commanded joint
    targets for a bundle acting on commands, its measured states otherwise."""
    if policy.target_source == "command":
        commands = dataset.commands
        if commands is None:  # the manifest matched, so the bundle's command table came from here
            raise UsageError("the bundle acts on commanded joint targets (`target` command) but "
                             "this dataset stores none; replay with `target` state",
                             path=dataset.path)
        return commands
    return dataset.states


def _check_frame(probe, emb: np.ndarray, state: np.ndarray, row: int, targets: np.ndarray,
                 expected_next: int, chk: dict[str, Any], tolerance: float = SELF_TOLERANCE) -> None:
    if row < 0:
        chk["not_in_index"] += 1
        return
    chk["frames_checked"] += 1
    stored = probe.stored_embedding(row)
    self_d = float(np.linalg.norm(emb.astype(np.float64) - stored))
    chk["max_self_distance"] = max(chk["max_self_distance"], self_d)
    tol = tolerance * float(np.linalg.norm(stored)) + 1e-6
    action = probe.act_on_embedding(emb, state)
    nb = probe.explain()[0]
    if self_d > tol:
        chk["misses"] += 1
    elif nb["row"] == row:
        chk["self_hits"] += 1
        expected = targets[expected_next].astype(np.float64) - state  # from the dataset itself
        if not np.array_equal(action, expected):
            chk["action_mismatches"] += 1
    elif nb["image_distance"] <= self_d + tol and tolerance == SELF_TOLERANCE:
        chk["duplicate_ties"] += 1
    elif float(np.linalg.norm(probe.stored_embedding(nb["row"]) - stored)) <= 1e-6 * float(np.linalg.norm(stored)) + 1e-6:
        chk["duplicate_ties"] += 1  # int8: another frame with the same stored embedding
    else:
        chk["misses"] += 1


def write_actions(result: ReplayResult, out: str | Path) -> Path:
    """Write the per-frame actions atomically as .npz or .csv (chosen by the suffix)."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".npz", ".csv"):
        raise UsageError(f"`out` must end in .npz or .csv, got {out.name!r}")
    if suffix == ".npz":
        with atomic_file(out) as f:
            np.savez(f, episode=result.episode, frame=result.frame, dataset_row=result.dataset_row,
                     action=result.actions, nearest_row=result.nearest_row,
                     nearest_distance=result.nearest_distance,
                     joint_names=np.array(result.joint_names))
        return out
    with atomic_file(out, "w") as f:
        w = csv.writer(f)
        w.writerow(["episode", "frame", "dataset_row", "nearest_row", "nearest_distance",
                    *(f"action.{j}" for j in result.joint_names)])
        for i in range(len(result.frame)):
            w.writerow([int(result.episode[i]), int(result.frame[i]), int(result.dataset_row[i]),
                        int(result.nearest_row[i]), repr(float(result.nearest_distance[i])),
                        *(repr(float(v)) for v in result.actions[i])])
    return out
