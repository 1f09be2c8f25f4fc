"""An MP4 of scored rollouts: one tile per episode in a grid, played side by side.

Frames are kept JPEG-compressed in memory while the episodes run one after another; a tile
whose episode has ended holds its last frame, framed green (success) or red (failure).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from holodex_cli.errors import UsageError


class RolloutVideo:
    def __init__(self, path: str | Path, tile: int = 128, fps: float = 10.0):
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise UsageError(f"`video` must name an .mp4 file, got {self.path}")
        self.tile = int(tile)
        self.fps = float(fps)
        self._episodes: list[tuple[list[bytes], bool]] = []
        self._current: list[bytes] = []

    def add_frame(self, rgb: np.ndarray) -> None:
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]),
                               [cv2.IMWRITE_JPEG_QUALITY, 85])
        if ok:
            self._current.append(buf.tobytes())

    def end_episode(self, success: bool) -> None:
        self._episodes.append((self._current, bool(success)))
        self._current = []

    def _tile(self, frames: list[bytes], i: int, success: bool, index: int) -> np.ndarray:
        t = self.tile
        if not frames:
            return np.zeros((t, t, 3), np.uint8)
        done = i >= len(frames) - 1
        img = cv2.imdecode(np.frombuffer(frames[min(i, len(frames) - 1)], np.uint8), cv2.IMREAD_COLOR)
        img = cv2.resize(img, (t, t)) if img.shape[:2] != (t, t) else img
        if done:
            colour = (60, 200, 60) if success else (40, 40, 220)  # BGR
            cv2.rectangle(img, (1, 1), (t - 2, t - 2), colour, 3)
        cv2.putText(img, str(index), (5, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                    cv2.LINE_AA)
        return img

    def write(self) -> Path:
        import imageio.v2 as imageio

        if self._current:
            self.end_episode(False)
        n = len(self._episodes)
        if n == 0:
            raise UsageError("no episodes to put in the video")
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        length = max(len(f) for f, _ in self._episodes) + int(self.fps)  # hold the end 1 s
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.partial.mp4")
        blank = np.zeros((self.tile, self.tile, 3), np.uint8)
        with imageio.get_writer(tmp, fps=self.fps, codec="libx264", quality=7,
                                macro_block_size=16, ffmpeg_log_level="error") as writer:
            for i in range(length):
                tiles = [self._tile(f, i, s, k) for k, (f, s) in enumerate(self._episodes)]
                tiles += [blank] * (rows * cols - n)
                grid = np.concatenate([np.concatenate(tiles[r * cols:(r + 1) * cols], axis=1)
                                       for r in range(rows)], axis=0)
                writer.append_data(grid[..., ::-1])  # BGR -> RGB
        tmp.replace(self.path)
        return self.path
