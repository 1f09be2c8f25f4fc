"""In-hand task (the paper's can spinning): spin an upright can on the upturned palm by about half a turn.

The rig, the placement, the success rule and the teacher are ``rotate``'s (palm up, wrist fixed,
a free object at a random position on the palm's front half; the mark held within 20 degrees of
the goal for 2 s); the objects are cans (upright cylinders of different radius, height and
colour, each with a pale mark on top: the only thing that shows a can's spin), and the goal is
the same visible orientation, the mark pointing towards the fingers, from a start 150-210
degrees clockwise of it, within 30 s, the can still upright in the hand. A can is turned only
by pinching it between two digits and sweeping (friction does the turning, and a pinched can
rolls further than the tips move: the teacher sizes its last stroke by how far the previous
one turned it), several strokes in a row, so a blind replay of a demo has to land each pinch
on a can that sits elsewhere.
"""

from __future__ import annotations

import math

from holodex_cli.sim.objects import ObjectSpec
from holodex_cli.sim.tasks.rotate import RotateTask


def _can(name, radius, half_height, rgba, split):
    return ObjectSpec(name=name, shape="disc", size=(radius, half_height), rgba=rgba, split=split)


CATALOGUE = (
    _can("red-can", 0.024, 0.017, (0.85, 0.15, 0.12, 1), "train"),
    _can("green-can", 0.020, 0.019, (0.2, 0.7, 0.25, 1), "train"),
    _can("blue-can", 0.026, 0.015, (0.15, 0.3, 0.85, 1), "train"),
    _can("yellow-can", 0.022, 0.016, (0.92, 0.85, 0.15, 1), "unseen"),
    _can("purple-can", 0.025, 0.018, (0.55, 0.2, 0.7, 1), "unseen"),
    _can("teal-can", 0.019, 0.017, (0.1, 0.6, 0.65, 1), "unseen"),
)


class CanSpinTask(RotateTask):
    name = "can-spin"
    description = ("spin the can on the upturned palm counter-clockwise until its mark points "
                   "towards the fingers (a 150-210 degree turn; within 20 degrees, kept there "
                   "for 2 s) within 30 s, without dropping or tipping it")
    catalogue = CATALOGUE
    turn_range = (math.radians(150), math.radians(210))
