"""What one ingest is asked to do (``IngestConfig``) and how one of its episodes is refused
(``EpisodeUnusable``: skipped and reported, the others kept)."""

from __future__ import annotations

from dataclasses import dataclass, field

from holodex_cli.errors import InputError
from holodex_cli.io.frames import Crop
from holodex_cli.io.ingest_options import check_bounds
from holodex_cli.io.video_config import VideoConfig

STALE_FRAME_PERIODS = 3  # default tolerance: a camera frame may be this many frame periods old
STATE_GAP_PERIODS = 5  # interpolating across a larger hole in the joint states drops the tick


class EpisodeUnusable(InputError):
    """One recording cannot join the dataset (the others can): ingest skips it and reports why
    in the manifest's ``skipped_episodes``; only when every episode is unusable is it an error."""

    def __init__(self, reason: str, *, path: object | None = None):
        self.reason = reason  # without the path: the skipped-episode entry names the source
        super().__init__(reason, path=path)


@dataclass
class IngestConfig:
    cameras: dict[str, str | None] = field(default_factory=dict)  # topic -> camera name (None: default)
    depth: dict[str, str] = field(default_factory=dict)  # depth topic -> camera name
    no_depth: bool = False
    state: str | None = None
    command: str | None = None
    hz: float = 5.0
    state_sync: str = "linear"  # or "nearest"
    tolerance: float | None = None  # max camera frame age in seconds (None: 3 frame periods)
    min_motion: float = 0.0  # L2 joint motion (rad) needed since the last kept frame
    # frame-skip k stored as the policies' default. 1 with VINN's min_step (which moves the
    # target on past pauses) beat 2 in closed loop on rotate and can-spin and, with buffer 40, matched it on spin
    # (development seeds 2000/3000; docs/results.md); without min_step, 2 had beaten 1 on spin
    skip: int = 1
    crop: dict[str, Crop] = field(default_factory=dict)  # camera name (or "*") -> x, y, w, h
    size: int | None = None  # stored images are size x size
    # how a frame that is not square becomes size x size: "crop" (default: the centre square of
    # the frame, or of `crop`, so nothing is distorted) or "squash" (resized as is: the aspect
    # ratio changes; what ingest did before 0.6.0)
    fit: str = "crop"
    time_source: str = "auto"  # "auto" | "header" | "log"
    salvage: bool = False
    fail_on_nan: bool = False
    workers: int = 0  # image decoding threads (0: min(4, CPU count))
    video: VideoConfig = field(default_factory=VideoConfig)  # video files beside recordings

    def validate(self) -> None:
        check_bounds(self)
