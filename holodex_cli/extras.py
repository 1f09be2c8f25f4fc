"""The distribution's name and its extras: what to install when a library is missing.

The name ``holodex`` on the Python package index belongs to another project, so this one is
published as ``holodex-vinn`` (the command and the import package keep their names). Its plain
install is a robot computer's: the torch-free runtime (numpy, ONNX Runtime, FAISS) and the
command line's shell; ``[train]`` adds what makes a policy (torch, the recording readers,
OpenCV, ...). A command that reaches a missing library fails with one line naming the extra,
built here from the module's name (``missing_extra``).
"""

from __future__ import annotations

DIST = "holodex-vinn"

# top-level module -> the extra that installs it
MODULE_EXTRAS = {
    "torch": "train", "torchvision": "train", "cv2": "train", "mcap": "train",
    "mcap_ros2": "train", "mcap_protobuf": "train", "foxglove_schemas_protobuf": "train",
    "google": "train", "zstandard": "train", "lz4": "train", "matplotlib": "train",
    "onnx": "train", "onnxruntime": "deploy", "faiss": "deploy", "numpy": "deploy",
    "mujoco": "sim", "imageio": "sim", "imageio_ffmpeg": "sim", "av": "video",
    "rosbags": "rosbags", "lerobot": "lerobot", "zmq": "serve", "submitit": "cluster",
    "ray": "cluster", "tensorboard": "logs",
}


def install_hint(extra: str) -> str:
    """The install line for one extra, e.g. ``pip install "holodex-vinn[train]"``."""
    return f'pip install "{DIST}[{extra}]"'


def missing_extra(error: ModuleNotFoundError, what: str = "this") -> str | None:
    """One line for an import of a module this project's extras provide (``what`` needs it),
    else None."""
    name = (getattr(error, "name", None) or "").split(".")[0]
    extra = MODULE_EXTRAS.get(name)
    if extra is None:
        return None
    return f"{what} needs {name}, which is not installed: {install_hint(extra)}"
