"""Every kind of artefact holodex writes, declared once.

An artefact is a directory with a ``manifest.json`` (``holodex_cli.manifests``). Its kind says
what the manifest's ``kind`` is, the format version this release writes, the versions it reads,
the top-level manifest fields every readable version carries, and what to do when one is
unusable. Each store writes and reads its manifests through its kind, so a version bump is one
edit here (and a reader for the old version in the store); ``inspect`` names any artefact from
this table without loading it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from holodex_cli.errors import InputError
from holodex_cli.manifests import MANIFEST, read_manifest, write_manifest


@dataclass(frozen=True)
class ArtefactKind:
    name: str  # the manifest's "kind"
    format_version: int  # what this release writes
    readable: tuple[int, ...]  # what this release reads
    fields: tuple[str, ...]  # top-level manifest fields of every readable version
    description: str  # what it is, for inspect
    fix: str  # what to do about one that cannot be used

    def write_manifest(self, directory: str | os.PathLike, **fields: Any) -> dict[str, Any]:
        missing = [f for f in self.fields if f not in fields]
        if missing:  # a writer's bug, never the user's input
            raise ValueError(f"a {self.name} manifest needs {', '.join(missing)}")
        return write_manifest(directory, self.name, self.format_version, **fields)

    def read_manifest(self, directory: str | os.PathLike) -> dict[str, Any]:
        """The manifest, checked: this kind, a readable version, every field present."""
        manifest = read_manifest(directory, self.name, self.readable)
        missing = [f for f in self.fields if f not in manifest]
        if missing:
            raise InputError(f"manifest has no {', '.join(map(repr, missing))}; {self.fix}",
                             path=Path(directory) / MANIFEST)
        return manifest


DATASET = ArtefactKind(
    "dataset", 1, (1,),
    ("num_frames", "num_episodes", "hz", "skip", "joint_names", "cameras", "episodes", "arrays"),
    "an aligned dataset of recorded episodes (holodex ingest)", "re-run ingest")
# 2: spec.input_stage (an older holodex would rebuild the network without it)
ENCODER = ArtefactKind(
    "encoder", 2, (1, 2), ("spec", "weights_sha256"),
    "a self-supervised image encoder (holodex train-encoder)", "retrain the encoder")
INDEX = ArtefactKind(
    "index", 1, (1,), ("config", "num_rows", "embedding_dim", "cameras", "joint_names"),
    "an embedding index over a dataset's frames (holodex build-index)", "rebuild the index")
# 2: manifest.sha256 beside the manifest; 3: ONNX graphs; 4: optional int8 encoder;
# 5: VINN's optional commanded-target table (tables/command.npy) and its `target` option;
# 6: encoder.input_stage (an older runtime's torch backend would rebuild the encoder without it)
POLICY = ArtefactKind(
    "policy", 6, (1, 2, 3, 4, 5, 6), ("policy", "encoder", "preprocess", "joint_names", "rate_hz", "files"),
    "a policy bundle a robot loads (holodex export)", "re-export the bundle")
SWEEP = ArtefactKind(
    "sweep", 1, (1,), ("config", "protocol", "protocol_fingerprint", "dataset"),
    "an ablation sweep's cells and results (holodex ablate)", "run the sweep again")
REPORT = ArtefactKind(
    "report", 1, (1,), ("sweeps", "cells", "tables", "figures"),
    "tables, figures and an HTML page made from sweeps (holodex report)", "make the report again")
SIM_RECORDING = ArtefactKind(
    "sim-recording", 1, (1,), ("config", "task", "objects", "joint_names", "episodes"),
    "demonstrations recorded in the simulated rig, as ROS 2 bags (holodex sim record)",
    "record them again")

# LeRobot's pretrained-model folder (config.json, model.safetensors, processors) with this
# manifest beside it: what holodex needs to run it in the sim (holodex_cli.peers)
PEER_POLICY = ArtefactKind(
    "peer-policy", 1, (1,), ("policy", "cameras", "camera_shapes", "image_size", "joint_names",
                             "rate_hz", "action", "config"),
    "LeRobot's ACT or Diffusion Policy trained on a holodex dataset (holodex train-policy)",
    "train it again")

KINDS: dict[str, ArtefactKind] = {k.name: k for k in (
    DATASET, ENCODER, INDEX, POLICY, SWEEP, REPORT, SIM_RECORDING, PEER_POLICY)}
