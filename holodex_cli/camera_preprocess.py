"""How one camera's stored frames are made from its raw images: the one type from ingest to runtime.

Ingest crops each raw image (``crop``, in source pixels) and resizes it to the stored size; the
encoder, the index and the bundle record the same description per camera, and the runtime applies
it to live frames (``source`` shape in, ``stored`` shape out). On disk it is a plain dict
(``to_dict``), the form every manifest has always carried. Standard library only: the runtime
reads it without torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

Crop = tuple[int, int, int, int]  # x, y, w, h in source pixels


@dataclass(frozen=True)
class CameraPreprocess:
    # in the order manifests have always listed them
    source_height: int  # the raw image, before crop and resize
    source_width: int
    crop: Crop | None  # x, y, w, h in source pixels, or None
    height: int  # the stored frame
    width: int

    def __post_init__(self) -> None:
        for name in ("source_height", "source_width", "height", "width"):
            object.__setattr__(self, name, int(getattr(self, name)))
        if self.crop is not None:
            crop = tuple(int(v) for v in self.crop)
            if len(crop) != 4:
                raise ValueError(f"a crop is x, y, w, h; got {list(self.crop)}")
            object.__setattr__(self, "crop", crop)

    @property
    def source_shape(self) -> tuple[int, int]:
        return self.source_height, self.source_width

    @property
    def stored_shape(self) -> tuple[int, int]:
        return self.height, self.width

    @classmethod
    def of_camera(cls, camera: Any) -> "CameraPreprocess":
        """From a dataset's ``CameraSpec`` (whose source size is unset when nothing was resized)."""
        return cls(source_height=camera.source_height or camera.height,
                   source_width=camera.source_width or camera.width,
                   crop=tuple(camera.crop) if camera.crop else None,
                   height=camera.height, width=camera.width)

    def to_dict(self) -> dict[str, Any]:
        return {"source_height": self.source_height, "source_width": self.source_width,
                "crop": list(self.crop) if self.crop else None,
                "height": self.height, "width": self.width}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "CameraPreprocess":
        return cls(source_height=d["source_height"], source_width=d["source_width"],
                   crop=d.get("crop") or None, height=d["height"], width=d["width"])


def preprocess_table(items: Mapping[str, Any]) -> dict[str, CameraPreprocess]:
    """camera -> CameraPreprocess, from the typed form or from a manifest's dicts."""
    return {name: p if isinstance(p, CameraPreprocess) else CameraPreprocess.from_dict(p)
            for name, p in items.items()}


def preprocess_dicts(table: Mapping[str, CameraPreprocess]) -> dict[str, dict[str, Any]]:
    """The on-disk form of ``preprocess_table``'s result."""
    return {name: p.to_dict() for name, p in preprocess_table(table).items()}
