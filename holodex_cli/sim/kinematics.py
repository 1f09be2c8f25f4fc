"""Fingertip inverse kinematics on a scratch copy of the model (the teacher's planner).

Damped least squares on one finger's four joints, within the joint limits. Runs on its own
``MjData`` so planning never disturbs the simulation.
"""

from __future__ import annotations

import numpy as np

from holodex_cli.sim import gl
from holodex_cli.sim.hand_mjcf import FINGER_JOINTS, JOINT_LIMITS

mujoco = gl.import_mujoco()


class FingerIK:
    def __init__(self, world):
        self.world = world
        self.model = world.model
        self.data = mujoco.MjData(self.model)
        self._jacp = np.zeros((3, self.model.nv))

    def forward(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Fingertip positions for hand joint vector ``q``."""
        self.data.qpos[self.world.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return {f: self.data.site_xpos[s].copy() for f, s in self.world.tip_sites.items()}

    def solve(self, finger: str, target: np.ndarray, q_init: np.ndarray, *,
              iterations: int = 40, damping: float = 2e-3, tol: float = 5e-4,
              ) -> tuple[np.ndarray, float]:
        """Joint vector with ``finger``'s tip at ``target`` (others as in ``q_init``) and the error (m)."""
        joints = FINGER_JOINTS[finger]
        lo, hi = JOINT_LIMITS[joints, 0], JOINT_LIMITS[joints, 1]
        q = np.array(q_init, float)
        site = self.world.tip_sites[finger]
        dofs = self.world.dof_adr[joints]
        target = np.asarray(target, float)
        err = np.inf
        for _ in range(iterations):
            self.data.qpos[self.world.qpos_adr] = q
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_comPos(self.model, self.data)
            delta = target - self.data.site_xpos[site]
            err = float(np.linalg.norm(delta))
            if err < tol:
                break
            mujoco.mj_jacSite(self.model, self.data, self._jacp, None, site)
            jac = self._jacp[:, dofs]
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(3), delta)
            norm = np.linalg.norm(step)
            if norm > 0.3:
                step *= 0.3 / norm
            q[joints] = np.clip(q[joints] + step, lo, hi)
        else:
            self.data.qpos[self.world.qpos_adr] = q
            mujoco.mj_kinematics(self.model, self.data)
            err = float(np.linalg.norm(target - self.data.site_xpos[site]))
        return q, err
