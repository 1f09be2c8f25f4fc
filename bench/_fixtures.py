"""Synthetic inputs built in code, for the benchmarks (and shared by the tests).

- ``make_dataset``: a small dataset in which each episode is a smooth joint trajectory and each
  frame draws a bright square whose position is a known function of the state, on a background
  whose colour depends on the episode, so an encoder can learn something and nearest neighbours
  are meaningful.
- ``cdr_encode``: ROS 2 CDR bytes of messages, encoded by mcap_ros2's writer.

``bench/`` never imports from ``tests/`` (``tests/test_layers.py`` checks it); the tests import
these from here (``tests/synthetic.py``, ``tests/io/recordings.py``).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import numpy as np

from holodex_cli.artifacts import atomic_directory
from holodex_cli.io.dataset import CameraSpec, Dataset, DatasetWriter

JOINTS = [f"joint_{i}.0" for i in range(16)]


def render_state(state: np.ndarray, size: int, background: np.ndarray) -> np.ndarray:
    img = np.empty((size, size, 3), np.uint8)
    img[:] = background
    s = max(2, size // 6)
    cy = int((np.tanh(state[0]) * 0.5 + 0.5) * (size - s))
    cx = int((np.tanh(state[1]) * 0.5 + 0.5) * (size - s))
    img[cy:cy + s, cx:cx + s] = (255, 255, 255)
    img[:2, :2] = (255, 0, 0)  # a red corner: channel order can be checked
    return img


COMMAND_LEAD = np.float32(0.25)  # rad: how far make_dataset's commands lead its states


def make_dataset(path: str | Path, *, episodes: int = 3, frames: int = 20,
                 cameras: tuple[str, ...] = ("cam_1",), size: int = 32, state_dim: int = 16,
                 skip: int = 1, seed: int = 0, depth: bool = False,
                 commands: bool = False) -> Dataset:
    """``commands``: also store commanded joint targets, each frame's state + ``COMMAND_LEAD``."""
    rng = np.random.default_rng(seed)
    specs = [CameraSpec(name=c, topic=f"/{c}/image", height=size, width=size,
                        source_height=size, source_width=size,
                        depth_topic=f"/{c}/depth" if depth else None) for c in cameras]
    with atomic_directory(path) as tmp:
        w = DatasetWriter(tmp, specs, JOINTS[:state_dim] if state_dim <= 16 else
                          [f"j{i}" for i in range(state_dim)], skip=skip, hz=5.0,
                          has_commands=commands)
        for e in range(episodes):
            w.begin_episode(f"episode_{e}", source=f"synthetic://{e}", metadata={"seed": seed})
            t = np.arange(frames) / 5.0
            phase = rng.uniform(0, 2 * np.pi, state_dim)
            states = (np.sin(t[:, None] * 0.8 + phase[None]) * 1.5).astype(np.float32)
            bg = rng.integers(0, 120, 3)
            imgs = np.stack([render_state(s, size, bg) for s in states])
            w.append(images={c: imgs for c in cameras}, states=states,
                     timestamps=(1_000_000_000 * (e * 1000 + t)).astype(np.int64),
                     tick_index=np.arange(frames),
                     commands=states + COMMAND_LEAD if commands else None,
                     depth={c: (imgs[..., 0].astype(np.uint16) * 4) for c in cameras} if depth else None)
            w.end_episode()
        w.close(source="synthetic")
    return Dataset.open(path)


def cdr_encode(schema_name: str, messages: Sequence[dict]) -> list[bytes]:
    """CDR bytes of ROS 2 messages, encoded by mcap_ros2's writer (public API, via a scratch file)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer as Ros2Writer

    from holodex_cli.io.ros2_schemas import SCHEMAS

    buf = io.BytesIO()
    w = Ros2Writer(buf, compression=CompressionType.NONE)
    schema = w.register_msgdef(schema_name, SCHEMAS[schema_name])
    for k, m in enumerate(messages):
        w.write_message("/x", schema, m, log_time=k)
    w.finish()
    buf.seek(0)
    return [m.data for _, _, m in make_reader(buf).iter_messages(log_time_order=False)]
