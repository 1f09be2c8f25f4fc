"""The policy bundle on disk: layout, manifest, and the hash check done at load.

A bundle is a directory that needs neither the dataset nor training code's extras::

    manifest.json           kind "policy": policy.type + options, encoder and preprocessing,
                            joint_names, rate_hz, versions, sha256 of every other file
    encoder/encoder.pt2     torch.export program: normalised (N, 3, S, S) float32 -> (N, F)
    encoder/backbone.pt     the bare backbone state dict (reference; ``encoder="state_dict"``)
    <type-specific files>   e.g. for "vinn": index/index.faiss and tables/*.npy

Shared by the exporter (which writes it) and the runtime (which reads it); stdlib only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from holodex_cli.artifacts import read_manifest, verify_files
from holodex_cli.errors import InputError, IntegrityError

KIND = "policy"
FORMAT_VERSION = 1
SUPPORTED_VERSIONS = (1,)
ENCODER_PROGRAM = "encoder/encoder.pt2"
ENCODER_STATE = "encoder/backbone.pt"


class BundleError(InputError, ValueError):
    """A bundle that cannot be loaded (missing, wrong kind or version, inconsistent)."""


class BundleIntegrityError(IntegrityError, ValueError):
    """A bundle file is missing or its sha256 differs from the manifest's: it was altered."""


@dataclass
class Bundle:
    path: Path
    manifest: dict[str, Any]

    @property
    def policy_type(self) -> str:
        return str(self.manifest["policy"]["type"])

    def file(self, rel: str) -> Path:
        return self.path / rel


def read_bundle(path: str | Path, *, verify: bool = True) -> Bundle:
    """Read the manifest; with ``verify`` check every listed file's sha256 (BundleIntegrityError)."""
    path = Path(path)
    try:
        manifest = read_manifest(path, KIND, SUPPORTED_VERSIONS)
    except InputError as e:
        raise BundleError(str(e)) from None
    for key in ("policy", "encoder", "preprocess", "joint_names", "rate_hz", "files"):
        if key not in manifest:
            raise BundleError(f"manifest has no {key!r}; re-export the bundle", path=path)
    if "type" not in manifest["policy"]:
        raise BundleError("manifest has no policy.type; re-export the bundle", path=path)
    if verify:
        verify_files(path, manifest["files"], "bundle", "re-export the bundle", BundleIntegrityError)
    return Bundle(path, manifest)
