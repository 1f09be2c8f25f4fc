"""What ingest is told about video files beside a recording (``--video``, ``--video-offset``,
``--video-tolerance``), validated once; no PyAV needed to build or check it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

from holodex_cli.errors import UsageError

VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".webm")
METADATA_RECORD = "holodex.video"  # episode metadata: topic -> JSON report (offset rule, checks)
MAX_VIDEO_TOLERANCE_S = 3600.0


@dataclass
class VideoConfig:
    # camera name or topic -> video file (one recording only); more than the auto-detected ones
    files: dict[str, str] = field(default_factory=dict)
    # frame time = offset + pts. None: the file's base-stamp tag, else the recording's start.
    # "+S"/"-S": S seconds after/before the recording's start; "S": S seconds on the recording clock.
    offset: str | None = None
    tolerance_s: float = 1.0  # a video whose duration differs from the recording's by more is reported
    auto: bool = True  # also read ``<recording>/<topic with dots>.mp4`` beside the recording
    # decoder threads per video stream; 0: FFmpeg chooses for a lone stream, one each where
    # several streams decode side by side (each in a thread of its own: faster than frame threads)
    threads: int = 0

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        if not (isinstance(self.tolerance_s, (int, float)) and math.isfinite(self.tolerance_s)
                and 0 < self.tolerance_s <= MAX_VIDEO_TOLERANCE_S):
            raise UsageError(f"video tolerance_s must be > 0 and at most {MAX_VIDEO_TOLERANCE_S:g} s, "
                             f"got {self.tolerance_s}")
        if self.offset is not None:
            self.offset_ns()
        if self.threads < 0:
            raise UsageError(f"video threads must be >= 0, got {self.threads}")

    def offset_ns(self) -> tuple[int, bool] | None:
        """(nanoseconds, relative to the recording start) of ``offset``, or None."""
        if self.offset is None:
            return None
        text = str(self.offset).strip()
        try:
            seconds = float(text)
        except ValueError:
            raise UsageError(f"video offset {self.offset!r}: expected seconds on the recording clock "
                             f"(e.g. 1700000000.25) or +S / -S from the recording's start") from None
        if not math.isfinite(seconds) or abs(seconds) > 1e11:
            raise UsageError(f"video offset {self.offset!r} is not a plausible time")
        return int(round(seconds * 1e9)), text[:1] in "+-"


def check_single_recording(cfg: VideoConfig, n_recordings: int) -> None:
    """``--video`` names one recording's files: refuse it for several."""
    if cfg.files and n_recordings > 1:
        raise UsageError(f"`video` CAMERA=FILE needs a single recording, got {n_recordings}; for several, "
                         f"put each recording's videos in a folder named after it (<recording>/<topic "
                         f"with dots>.mp4)")


def parse_videos(values: Iterable[str]) -> dict[str, str]:
    """``CAMERA=FILE`` -> {camera (name or topic): file}."""
    out: dict[str, str] = {}
    for v in values:
        camera, sep, path = v.partition("=")
        if not sep or not camera or not path:
            raise UsageError(f"`video` {v!r}: expected CAMERA=FILE (e.g. cam_1=cam_1.mp4)")
        if camera in out:
            raise UsageError(f"`video` {camera} given twice")
        out[camera] = path
    return out
