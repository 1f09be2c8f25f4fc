"""Pass 2's plan for one episode: a slot per stored image stream (how its frames are cropped
and resized) and which messages feed which dataset rows."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from holodex_cli.io.align import Alignment
from holodex_cli.io.dataset import CameraSpec
from holodex_cli.io.frames import Crop, OddSizedFrame, Slot
from holodex_cli.io.recording import Recording
from holodex_cli.io.scan import Stream
from holodex_cli.io.topics import Selection


def _fits(crop: Crop | None, hw: tuple[int, int]) -> bool:
    return crop is None or (crop[0] + crop[2] <= hw[1] and crop[1] + crop[3] <= hw[0])


@dataclass
class ResizingSlot(Slot):
    """A slot whose frames may change size within the recording: resized to the stored size where
    it is resized anyway (``size``, or a crop that still fits the frame); otherwise such a frame
    is dropped (``OddSizedFrame``: its ticks are left out and counted, as corrupt frames are)."""

    stored_hw: tuple[int, int] | None = None  # with `size`: every frame is stored at this size

    def process(self, pixels: np.ndarray) -> np.ndarray:
        hw = (int(pixels.shape[0]), int(pixels.shape[1]))
        if hw == self.source_hw:
            return super().process(pixels)
        size = self.size or self.stored_hw
        if size is None or not _fits(self.crop, hw):
            hint = ("`size` S stores every frame at S x S" if size is None else
                    f"the crop {','.join(map(str, self.crop or ()))} does not fit it")
            raise OddSizedFrame(f"a frame of {hw[1]}x{hw[0]} where the camera's are "
                                f"{self.source_hw[1]}x{self.source_hw[0]} ({hint})")
        return Slot.process(dataclasses.replace(self, source_hw=hw, size=size), pixels)


def _depth_crop(crop: Crop | None, colour_hw: tuple[int, int], depth_hw: tuple[int, int]) -> Crop | None:
    """The colour crop in depth pixels (scaled when the depth image has another size)."""
    if crop is None or colour_hw == depth_hw:
        return crop
    sy, sx = depth_hw[0] / colour_hw[0], depth_hw[1] / colour_hw[1]
    x, y, w, h = crop
    return (int(round(x * sx)), int(round(y * sy)), max(1, int(round(w * sx))), max(1, int(round(h * sy))))


def slots(sel: Selection, specs: list[CameraSpec], rec: Recording, *, sized: bool = False) -> dict[str, Slot]:
    """topic -> slot, for every stored image stream (resize only where the size changes;
    ``sized``: `size` was given, so a frame of another size is resized too)."""
    kinds = {t: info.kind or "" for t, info in rec.topics().items()}
    out: dict[str, Slot] = {}
    for cam, spec in zip(sel.cameras, specs):
        size = (spec.height, spec.width)
        c = sel.probes[cam.topic]
        out[cam.topic] = ResizingSlot(f"image:{cam.name}", cam.topic, kinds[cam.topic], False,
                                      (c.height, c.width), spec.crop,
                                      size if spec.crop or size != (c.height, c.width) else None,
                                      stored_hw=size if sized else None)
        if cam.depth_topic:
            d = sel.probes[cam.depth_topic]
            crop = _depth_crop(spec.crop, (c.height, c.width), (d.height, d.width))
            out[cam.depth_topic] = ResizingSlot(f"depth:{cam.name}", cam.depth_topic, kinds[cam.depth_topic],
                                                True, (d.height, d.width), crop,
                                                size if crop or size != (d.height, d.width) else None,
                                                stored_hw=size if sized else None)
    return out


def needs(sel: Selection, streams: dict[str, Stream], al: Alignment) -> dict[str, dict[int, list[int]]]:
    """topic -> message ordinal -> the dataset rows (within the episode) that use it."""
    out: dict[str, dict[int, list[int]]] = {}
    for cam in sel.cameras:
        for key, topic in ((f"image:{cam.name}", cam.topic), (f"depth:{cam.name}", cam.depth_topic)):
            if topic is None:
                continue
            ordinals = streams[topic].ordinals[al.frame_index[key]]
            per: dict[int, list[int]] = {}
            for row, o in enumerate(ordinals.tolist()):
                per.setdefault(o, []).append(row)
            out[topic] = per
    return out
