"""Small synthetic datasets built in code, shared by the tests of every stage.

One copy, in ``bench/_fixtures.py`` (the benchmarks build the same datasets and may not import
from ``tests/``): each episode is a smooth joint trajectory; each frame draws a bright square
whose position is a known function of the state, on a background whose colour depends on the
episode, so an encoder can learn something and nearest neighbours are meaningful.
"""

from __future__ import annotations

from bench._fixtures import JOINTS, make_dataset, render_state

__all__ = ["JOINTS", "make_dataset", "render_state"]
