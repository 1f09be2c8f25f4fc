"""One simulated rig: the compiled MuJoCo model of hand + task object, its state and cameras.

The robot state a policy sees is the 16 hand joint positions only; the object's pose lives in
the physics state and is reachable only through the task (privileged, for the teacher and the
success check).
"""

from __future__ import annotations


import numpy as np

from holodex_cli.sim import gl, hand_mjcf, scene
from holodex_cli.sim.objects import ObjectSpec

mujoco = gl.import_mujoco()

JOINT_NAMES = hand_mjcf.JOINT_NAMES
JOINT_LIMITS = hand_mjcf.JOINT_LIMITS


class SimWorld:
    """Hand + one task object. ``step`` advances physics; ``render`` draws a camera."""

    def __init__(self, task, obj: ObjectSpec, max_image_size: int = 128, variation=None):
        self.task = task
        self.object = obj
        bodies, assets = task.mjcf(obj)
        self.rig = getattr(task, "rig", scene.PALM_DOWN)
        # a sim.variation.SceneVariation (varied lights, textures, cameras, distractors and
        # sensor noise) or None: the clean scene
        self.variation = variation
        self._noise_rngs: dict[str, np.random.Generator] = {}  # one stream per camera
        self.xml = scene.scene_xml(bodies, assets, max_image_size=max_image_size, rig=self.rig,
                                   variation=variation)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        self.qpos_adr = np.array([m.jnt_qposadr[i] for i in ids])
        self.dof_adr = np.array([m.jnt_dofadr[i] for i in ids])
        self.actuator_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"act_{n}")
                                      for n in JOINT_NAMES])
        self.tip_sites = {f: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{f}_tip")
                          for f in hand_mjcf.FINGERS}
        self.tip_geoms = {f: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{f}_tip")
                          for f in hand_mjcf.FINGERS}
        self.timestep = float(m.opt.timestep)
        self.max_image_size = int(max_image_size)
        self._renderer = None

    # -- state ---------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, hand_q: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        q = np.clip(np.asarray(hand_q, float), JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        self.data.qpos[self.qpos_adr] = q
        self.data.ctrl[self.actuator_ids] = q
        mujoco.mj_forward(self.model, self.data)

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[self.qpos_adr].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[self.dof_adr].copy()

    def joint_efforts(self) -> np.ndarray:
        """Actuator torques (N m) of the PD loop."""
        return self.data.actuator_force[self.actuator_ids].copy()

    def target(self) -> np.ndarray:
        return self.data.ctrl[self.actuator_ids].copy()

    def set_target(self, q: np.ndarray) -> np.ndarray:
        """Set the joint-position target (clipped to the joint limits); returns what was set."""
        q = np.asarray(q, float).reshape(len(JOINT_NAMES))
        q = np.clip(np.nan_to_num(q, nan=0.0), JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        self.data.ctrl[self.actuator_ids] = q
        return q

    @staticmethod
    def target_ramp(start: np.ndarray, end: np.ndarray, steps: int) -> np.ndarray:
        """(steps, joints): targets moving linearly from ``start`` to ``end`` over ``steps``
        physics steps (row i = start + (i + 1) / steps * (end - start), clipped to the limits)."""
        fractions = np.arange(1, steps + 1) / steps
        path = start[None, :] + fractions[:, None] * (end - start)[None, :]
        return np.clip(path, JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])

    def put_target(self, q: np.ndarray) -> None:
        """Set a target already clipped (a ``target_ramp`` row): the per-step fast path."""
        self.data.ctrl[self.actuator_ids] = q

    def step(self, n: int = 1) -> None:
        mujoco.mj_step(self.model, self.data, nstep=int(n))

    def tip_position(self, finger: str) -> np.ndarray:
        return self.data.site_xpos[self.tip_sites[finger]].copy()

    # -- cameras -------------------------------------------------------------------------
    def render(self, camera: str, height: int, width: int, depth: bool = False,
               noise: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """What ``camera`` sees: in a varied scene with the sensor's gain and noise (the
        compression is the recorder's or the scoring loop's: ``SceneVariation.compress``).
        Each camera's noise is its own seeded stream; ``noise=False`` (a rollout video's
        frames) leaves it out and draws nothing from it."""
        if self._renderer is None:
            from holodex_cli.sim.render import CameraRenderer

            self._renderer = CameraRenderer(self.model, self.max_image_size, self.max_image_size)
        rgb, z = self._renderer.render(self.data, camera, height, width, depth)
        if self.variation is not None and noise:
            if camera not in self._noise_rngs:
                key = [self.variation.noise_seed, *camera.encode()]
                self._noise_rngs[camera] = np.random.default_rng(np.random.SeedSequence(key))
            rgb = self.variation.sensor(rgb, self._noise_rngs[camera])
        return rgb, z

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
