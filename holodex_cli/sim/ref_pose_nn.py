"""The ``pose-nn`` reference: VINN with a perfect encoder, i.e. retrieval by the object's true pose.

Privileged, like the teacher, and only possible in the sim: at every tick the demo frame t* is
the one whose recorded object pose (``sim.privileged``, the task's own ``pose_error`` cost: mm
and degrees) plus ``JOINT_WEIGHT`` x the joint-state distance (rad) is smallest, with the image
policy's rule around it (k = 1, the recency buffer, the default ``min_step``,
``a_t = s_{t*+k} - s_t``, the default ``target``). It shows what
retrieval by the true pose does with those demos: an image policy well below it has an encoder
problem, one level with it is limited by the demos and the action rule. It is not a strict
ceiling (the image policy scored above it on can-spin: the images also show where the fingers
touch the object, which the pose cost leaves out).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from holodex_cli.errors import InputError
from holodex_cli.vinn_core.retrieval import RecencyBuffer, VinnOptions, last_rows, unfinished
from holodex_cli.vinn_core.vinn import vinn_actions
from holodex_cli.sim import privileged
from holodex_cli.sim.references import demo_targets, open_demos

# 1 rad of joint-state distance (L2 over the 16 joints) costs as much as 25 mm or 25 degrees of
# object-pose error: the hand's configuration and the object's both decide the next move.
JOINT_WEIGHT = 25.0


class PoseNNPolicy:
    """Nearest demo frame by (true object pose, joint state) -> its state k rows later."""

    def __init__(self, demos, *, k_ahead: int | None = None, buffer: int | None = None,
                 joint_weight: float = JOINT_WEIGHT):
        ds = open_demos(demos)
        self.dataset_path = str(ds.path)
        self.name = f"pose-nn:{ds.path}"
        self.cameras: list[str] = []  # reads the sim's state, renders nothing
        self.camera_shapes: dict[str, tuple[int, int]] = {}
        self.joint_names = list(ds.joint_names)
        self.rate_hz = float(ds.hz)
        self.options = VinnOptions(k=1, weighting="nearest", mode="current",
                                   k_ahead=ds.skip if k_ahead is None else int(k_ahead),
                                   buffer=VinnOptions.buffer if buffer is None else int(buffer)
                                   ).validate()
        poses = privileged.dataset_poses(ds)
        self.rows = np.array([r for r, p in enumerate(poses) if p is not None], dtype=np.int64)
        if not len(self.rows):
            raise InputError("pose-nn needs demos recorded in this sim (their recordings carry "
                             "the object's track); this dataset has none", path=ds.path)
        keys = poses[self.rows[0]].keys()
        self.table = {k: np.array([poses[r][k] for r in self.rows]) for k in keys}
        objects = privileged.dataset_objects(ds)
        self.table_objects = [objects[r] for r in self.rows]
        self.states = np.asarray(ds.states, dtype=np.float64)
        self.row_states = self.states[self.rows]  # the candidates' states, gathered once
        self.targets = demo_targets(ds, self.options)
        self.next_row = np.asarray(ds.next_indices(self.options.k_ahead), dtype=np.int64)
        self.episode = np.asarray(ds.episode_index, dtype=np.int64)
        self.last_row = last_rows(self.episode)
        self.joint_weight = float(joint_weight)
        self.buffer = RecencyBuffer(self.options.buffer)
        self._sim: tuple[Any, Any, Any] | None = None
        self._last: list[dict[str, Any]] = []

    def attach_sim(self, world, task, start) -> None:
        self._sim = (world, task, start.setup)

    def reset(self) -> None:
        self.buffer.clear()
        self._last = []

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray) -> np.ndarray:
        if self._sim is None:
            raise RuntimeError("pose-nn reads the sim's object pose: score it with sim eval")
        world, task, setup = self._sim
        live = privileged.current_pose(task, world, setup)
        s = np.asarray(state, dtype=np.float64)
        cost = np.asarray(privileged.pose_error(task, live, self.table, world.object,
                                                self.table_objects)["cost"], dtype=np.float64)
        cost = cost + self.joint_weight * np.linalg.norm(self.row_states - s, axis=1)
        if self.options.min_step > 0:  # the image policy's filter: pass over finished demos
            alive = unfinished(self.rows, s, self.states, self.next_row, self.last_row, self.options)
            cost = np.where(alive, cost, np.inf)
        if len(self.buffer):  # as the search: a buffer that would leave no movable frame is ignored
            held = self.buffer.contains(self.rows)
            if (~held & np.isfinite(cost)).any():
                cost = np.where(held, np.inf, cost)
        i = int(np.argmin(cost))
        row = int(self.rows[i])
        action = vinn_actions(np.array([[row]]), np.ones((1, 1)), self.states, self.next_row,
                              current=s[None], mode="current", last_row=self.last_row,
                              min_step=self.options.min_step, targets=self.targets)[0]
        self.buffer.add(np.array([row]))
        self._last = [{"policy": "pose-nn", "row": row, "dataset_row": row,
                       "episode": int(self.episode[row]), "next_row": int(self.next_row[row]),
                       "cost": float(cost[i]), "weight": 1.0}]
        return action

    def explain(self) -> list[dict[str, Any]]:
        return [dict(d) for d in self._last]
