"""The policy bundle on disk: layout, manifest, and the hash check done at load.

A bundle is a directory that needs neither the dataset nor training code's extras::

    manifest.json           kind "policy": policy.type + options, encoder and preprocessing,
                            joint_names, rate_hz, versions, sha256 of every other file
    manifest.sha256         sha256 of manifest.json but its files list (format 2): the
                            manifest's content is covered by the integrity check too
    encoder/encoder.onnx    the encoder as an ONNX graph (format 3): float32 (N, 3, S, S) input
                            "images" -> (N, F) "features", dynamic N, opset ``encoder.onnx_opset``;
                            what the ONNX backend runs (checked against torch at export)
    encoder/encoder.int8.onnx  optional (format 4, ``export --quantize int8``): the same graph
                            statically quantized to int8, run only with ``precision="int8"``;
                            its retrieval check is in the manifest's ``encoder.int8_*`` fields
    encoder/backbone.pt     the bare backbone state dict: what the torch backend loads (tensors
                            only, ``weights_only``) into the architecture it rebuilds from
                            ``encoder.arch``
    encoder/encoder.pt2     torch.export program (for other tools; the runtime does not load it:
                            ``torch.export.load`` unpickles, which can run code)
    <type-specific files>   e.g. for "vinn": index/index.faiss and tables/*.npy; for "bc":
                            bc/head.pt (+ bc/head.onnx from format 3)

Format 1 and 2 bundles (no ONNX) still load, with the torch backend; format 3 ones (no int8
encoder) with either backend, at float precision.

Trust model: loading checks the manifest against ``manifest.sha256`` and every file against the
manifest's sha256 list, reads only files that are on that list and inside the bundle, and
reads them as data (tensors, .npy without pickles, FAISS). The hashes catch damage and edits,
not a forger who re-hashes; what makes a downloaded bundle safe is that nothing in it is code.

Shared by the exporter (which writes it) and the runtime (which reads it); stdlib only.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from holodex_cli.artefact_kinds import POLICY
from holodex_cli.artifacts import artefact_file, check_manifest_seal, verify_files
from holodex_cli.errors import InputError, IntegrityError

FIX = POLICY.fix
log = logging.getLogger(__name__)
ENCODER_PROGRAM = "encoder/encoder.pt2"
ENCODER_STATE = "encoder/backbone.pt"
ENCODER_ONNX = "encoder/encoder.onnx"
ENCODER_INT8_ONNX = "encoder/encoder.int8.onnx"
ONNX_OPSET = 17
# the int8 encoder's check at export (``holodex_cli.bundle.vinn``) and in ``act``'s replay
INT8_MIN_AGREEMENT = 0.99  # nearest row of the int8 embedding == that of the stored one
INT8_MAX_REL_ERROR = 0.3  # |e_int8 - e| / |e| on every checked frame: a sanity bound (measured:
# ResNet-18 at 128 px on sim frames max 0.027, median 0.020; the tests' "small" at 32 px max 0.21);
# the retrieval agreement is the gate that matters
HEAD_PROGRAM = "bc/head.pt2"  # "bc" bundles; for other tools, not loaded by the runtime
HEAD_STATE = "bc/head.pt"
HEAD_ONNX = "bc/head.onnx"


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
        """A file the manifest names: inside the bundle and on its hash list, else BundleError."""
        return artefact_file(self.path, rel, self.manifest["files"], what="bundle", fix=FIX,
                             error=BundleError)


def read_bundle(path: str | Path, *, verify: bool = True) -> Bundle:
    """Read the manifest; with ``verify`` check every listed file's sha256 (BundleIntegrityError)."""
    path = Path(path)
    try:
        manifest = POLICY.read_manifest(path)
    except InputError as e:
        raise BundleError(str(e)) from None
    if not isinstance(manifest["policy"], dict) or "type" not in manifest["policy"]:
        raise BundleError(f"manifest has no policy.type; {FIX}", path=path)
    if not isinstance(manifest["files"], dict):
        raise BundleError(f"manifest's files is not a list of sha256 by path; {FIX}",
                          path=path)
    for rel in manifest["files"]:
        artefact_file(path, rel, what="bundle", fix=FIX, error=BundleError)
    if verify:
        if manifest["format_version"] >= 2:
            check_manifest_seal(path, manifest, "bundle", FIX, BundleIntegrityError)
        else:
            log.warning("%s: a format 1 bundle, whose manifest is not covered by its hash check; "
                        "re-export it with this version", path)
        verify_files(path, manifest["files"], "bundle", FIX, BundleIntegrityError)
    return Bundle(path, manifest)
