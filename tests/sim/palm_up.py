"""Helpers for the palm-up tasks' tests (rotate, can-spin): place the object (running the
teacher and timing a hold: ``tests.sim.episode_runs``)."""

import math

from holodex_cli.sim import gl
from holodex_cli.sim.tasks.rotate import PALM_TOP, half_height

mujoco = gl.import_mujoco()


def place(world, yaw, x=0.0, y=-0.04, z=None):
    """Put the free object at (x, y), resting on the palm unless ``z`` is given, at ``yaw``."""
    z = PALM_TOP + half_height(world.object) if z is None else z
    adr = world.rot_qadr
    world.data.qpos[adr:adr + 7] = (x, y, z, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
    world.data.qvel[:] = 0
    mujoco.mj_forward(world.model, world.data)
