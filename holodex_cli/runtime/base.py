"""The runtime's base class: bundle loading, input validation, preprocessing and the encoder.

``Policy.load(path, **overrides)`` reads the bundle, checks every file's sha256, and builds the
class registered for its ``policy.type`` (``POLICY_TYPES``). A type subclass implements
``_configure`` (read its own files and options) and ``act_on_embedding`` (embedding + state ->
action); everything about images lives here, so every type sees its inputs prepared the same way.

Image rule, per camera: an image of the *raw* camera size (``camera_shapes``) is cropped and
resized exactly as ingest did (``imageops.crop_resize``, or its numpy twin
``runtime.preprocess.crop_resize`` with the ONNX backend: equal bit for bit); an image already
at the dataset's *stored* size (``stored_shapes``) is taken as is, so replaying dataset frames
reproduces the index. Any other shape is a ValueError. The encoder backend
(``holodex_cli.runtime.encoders``: ONNX Runtime or torch) then resizes to the encoder's input
size, normalises and embeds. Imports numpy (and faiss in the VINN type); torch only with the
torch backend.

Nothing in a bundle is executed: ONNX graphs are data run by ONNX Runtime; with the torch
backend the encoder's architecture is rebuilt in code from ``encoder.arch``
(``holodex_cli.runtime.architectures``) and its weights read with
``torch.load(weights_only=True)``; every file read is on the manifest's sha256 list and inside
the bundle (``Bundle.file``), and the manifest itself is checked against ``manifest.sha256``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np

from holodex_cli.bundle.format import Bundle, BundleError, read_bundle
from holodex_cli.camera_preprocess import preprocess_table
from holodex_cli.registry import load
from holodex_cli.runtime.encoders import BACKENDS, OnnxEncoder, TorchEncoder, choose_backend

# policy.type -> "module:Class"; a new type (e.g. "bc") is one line here plus its module.
POLICY_TYPES: dict[str, str] = {"vinn": "holodex_cli.runtime.vinn:VinnPolicy",
                                "bc": "holodex_cli.runtime.bc:BCPolicy"}
CHANNEL_ORDERS = ("RGB", "BGR")
PRECISIONS = ("float32", "int8")


@dataclass
class RuntimeOptions:
    """Options of the runtime itself (not of the policy); given to ``Policy.load``."""

    threads: int = 1  # ONNX Runtime / torch and FAISS intra-op threads (torch's and FAISS'
    # are set process-wide at load)
    backend: str = "auto"  # onnx | torch | auto (onnx when ONNX Runtime and the bundle have it)
    encoder: str = "state_dict"  # the only one: weights (tensors only) into a rebuilt architecture
    channels_last: bool | None = None  # channels-last encoder input; None: as exported (yes)
    # encoder precision: "float32" (the default: ONNX checked against torch within 1e-4) or
    # "int8" (ONNX backend only; bundles exported with --quantize int8, whose retrieval check
    # is in the manifest: encoder.int8_*)
    precision: str = "float32"

    def validate(self) -> "RuntimeOptions":
        if not isinstance(self.threads, (int, np.integer)) or self.threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {self.threads!r}")
        if self.encoder == "exported":
            raise ValueError("encoder='exported' is no longer supported: torch.export.load unpickles "
                             "the program, which can run code from the bundle; the runtime loads "
                             "the bare weights (encoder='state_dict') instead")
        if self.encoder != "state_dict":
            raise ValueError(f"encoder must be 'state_dict', got {self.encoder!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if self.channels_last not in (None, True, False):
            raise ValueError(f"channels_last must be True, False or None, got {self.channels_last!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.precision == "int8" and self.backend == "torch":
            raise ValueError("precision='int8' runs the bundle's int8 ONNX encoder: use backend='onnx' "
                             "(or 'auto'), not 'torch'")
        return self


RUNTIME_OPTIONS = tuple(f.name for f in dataclasses.fields(RuntimeOptions))


def policy_class(policy_type: str) -> type["Policy"]:
    if policy_type not in POLICY_TYPES:
        raise BundleError(f"policy type {policy_type!r} is not supported by this runtime "
                          f"(supported: {', '.join(POLICY_TYPES)}); update holodex")
    return load(POLICY_TYPES[policy_type])


class Policy:
    """A loaded policy bundle; implements ``holodex_cli.policy.PolicyLike``."""

    policy_type: ClassVar[str] = ""
    option_names: ClassVar[tuple[str, ...]] = ()  # the type's overridable options

    cameras: list[str]
    camera_shapes: dict[str, tuple[int, int]]  # raw (height, width) per camera
    stored_shapes: dict[str, tuple[int, int]]  # the dataset's stored (height, width) per camera
    joint_names: list[str]
    rate_hz: float

    @classmethod
    def load(cls, path: str | Path, *, verify: bool = True, **overrides: Any) -> "Policy":
        """Load a bundle; ``overrides`` replace export-time options (e.g. ``k=1``) or set
        runtime options (``threads``, ``backend``, ``encoder``, ``channels_last``,
        ``precision``)."""
        bundle = read_bundle(path, verify=verify)
        impl = policy_class(bundle.policy_type)
        if not issubclass(impl, cls):
            raise BundleError(f"is a {bundle.policy_type!r} policy, not a {cls.__name__}", path=path)
        unknown = sorted(set(overrides) - set(RUNTIME_OPTIONS) - set(impl.option_names))
        if unknown:
            raise ValueError(f"unknown option(s) {', '.join(unknown)}; {bundle.policy_type} policies "
                             f"take {', '.join(impl.option_names)} and runtime options "
                             f"{', '.join(RUNTIME_OPTIONS)}")
        runtime = RuntimeOptions(**{k: v for k, v in overrides.items() if k in RUNTIME_OPTIONS})
        policy_overrides = {k: v for k, v in overrides.items() if k not in RUNTIME_OPTIONS}
        return impl(bundle, runtime.validate(), policy_overrides)

    def __init__(self, bundle: Bundle, runtime: RuntimeOptions, overrides: dict[str, Any]):
        try:
            self._setup(bundle, runtime, overrides)
        except (KeyError, TypeError, AttributeError, IndexError, RuntimeError) as e:
            # a manifest with missing or ill-typed fields, or a file FAISS/numpy cannot read
            raise BundleError(f"inconsistent bundle ({e.__class__.__name__}: "
                              f"{str(e).splitlines()[0][:200] if str(e) else ''}); re-export it",
                              path=bundle.path) from None

    def _setup(self, bundle: Bundle, runtime: RuntimeOptions, overrides: dict[str, Any]) -> None:
        self.bundle = bundle
        self.runtime = runtime
        m = bundle.manifest
        pre = m["preprocess"]
        self.cameras = list(pre["cameras"])
        try:
            cams = preprocess_table({c: pre["camera_preprocess"][c] for c in self.cameras})
        except ValueError as e:  # e.g. a crop that is not x, y, w, h
            raise BundleError(f"inconsistent bundle (camera_preprocess: {e}); re-export it",
                              path=bundle.path) from None
        self.camera_shapes = {c: cams[c].source_shape for c in self.cameras}
        self.stored_shapes = {c: cams[c].stored_shape for c in self.cameras}
        self._crops = {c: cams[c].crop for c in self.cameras}
        self.joint_names = list(m["joint_names"])
        self.rate_hz = float(m["rate_hz"])
        enc = m["encoder"]
        self.image_size = int(enc["image_size"])
        self.mean = [float(v) for v in enc["mean"]]
        self.std = [float(v) for v in enc["std"]]
        self.embedding_dim = int(enc["feature_dim"]) * len(self.cameras)
        if runtime.channels_last is None:
            runtime.channels_last = enc.get("memory_format") == "channels_last"
        if runtime.precision == "int8":
            if not enc.get("onnx_int8"):
                raise BundleError("has no int8 encoder; export it with `quantize` int8, or load it "
                                  "with precision='float32'", path=bundle.path)
            if runtime.backend == "auto":
                runtime.backend = "onnx"
        runtime.backend = choose_backend(runtime.backend, bundle, self._onnx_files(m))
        if runtime.backend == "onnx":
            from holodex_cli.runtime.preprocess import crop_resize

            graph = enc["onnx_int8"] if runtime.precision == "int8" else enc["onnx"]
            self._encoder: OnnxEncoder | TorchEncoder = OnnxEncoder(bundle, enc, runtime.threads,
                                                                    graph=graph)
        else:
            from holodex_cli.imageops import crop_resize  # type: ignore[assignment]

            self._encoder = TorchEncoder(bundle, enc, runtime.threads, bool(runtime.channels_last))
        self._crop_resize = crop_resize
        self._configure(m, overrides)

    def _onnx_files(self, manifest: dict[str, Any]) -> list[str | None]:
        """The ONNX files the ONNX backend needs (a type with more, e.g. BC's head, adds them)."""
        return [manifest["encoder"].get("onnx")]

    # -- hooks for policy types ----------------------------------------------------------
    def _configure(self, manifest: dict[str, Any], overrides: dict[str, Any]) -> None:
        """Read the type's own files and options (``overrides`` are the type's options)."""
        raise NotImplementedError

    def act_on_embedding(self, embedding: np.ndarray, state: np.ndarray) -> np.ndarray:
        """(E,) float32 embedding and validated (D,) float64 state -> (D,) float64 action."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget per-episode memory before a new episode."""

    def explain(self) -> list[dict[str, Any]]:
        """What the last action was based on."""
        return []

    def options(self) -> dict[str, Any]:
        """The policy's effective options."""
        return {}

    # -- public API ------------------------------------------------------------------------
    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray, *,
            channel_order: str = "RGB") -> np.ndarray:
        """Images (camera -> HxWx3 uint8) and the current joint state -> joint-space action.

        ``channel_order`` declares the images' order: "RGB" (default) or "BGR" (converted).
        The robot moves towards ``state + action`` (float64, order = ``joint_names``), a target
        for the end of the tick (``1 / rate_hz`` s), interpolated over it as the sim does.
        """
        s = self.check_state(state)
        return self.act_on_embedding(self.embed(images, channel_order=channel_order), s)

    def embed(self, images: Mapping[str, np.ndarray], *, channel_order: str = "RGB") -> np.ndarray:
        """The (E,) float32 embedding the policy searches with (cameras concatenated)."""
        return self._encoder.embed(self.frames(images, channel_order=channel_order))

    def model_input(self, images: Mapping[str, np.ndarray], *, channel_order: str = "RGB"):
        """Validated, preprocessed (C, 3, S, S) float32 encoder input, one row per camera
        (a numpy array with the ONNX backend, a torch tensor with the torch one)."""
        return self._encoder.model_input(self.frames(images, channel_order=channel_order))

    def frames(self, images: Mapping[str, np.ndarray], *, channel_order: str = "RGB"
               ) -> list[np.ndarray]:
        """Validated (H, W, 3) uint8 RGB frames at the stored size, one per camera in order."""
        if channel_order not in CHANNEL_ORDERS:
            raise ValueError(f"channel_order must be 'RGB' or 'BGR', got {channel_order!r}")
        if not isinstance(images, Mapping):
            raise ValueError(f"images must be a dict of camera name -> HxWx3 uint8 array, got "
                             f"{type(images).__name__}")
        unknown = [c for c in images if c not in self.cameras]
        if unknown:
            raise ValueError(f"unknown camera(s) {', '.join(map(repr, unknown))}; this policy takes "
                             f"{', '.join(self.cameras)}")
        parts = []
        for cam in self.cameras:
            if cam not in images:
                raise ValueError(f"missing image for camera {cam!r}; this policy takes "
                                 f"{', '.join(self.cameras)}")
            parts.append(self._prepare(cam, images[cam], channel_order)[0])
        return parts

    def check_state(self, state: np.ndarray) -> np.ndarray:
        """(D,) float64 copy of a valid state; ValueError naming what is wrong otherwise."""
        try:
            s = np.array(state, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"state must be {len(self.joint_names)} numbers, got "
                             f"{type(state).__name__}") from None
        if s.shape != (len(self.joint_names),):
            raise ValueError(f"state must have shape ({len(self.joint_names)},) in the order "
                             f"{self.joint_names[0]} .. {self.joint_names[-1]}, got shape {s.shape}")
        bad = np.flatnonzero(~np.isfinite(s))
        if len(bad):
            raise ValueError(f"state contains NaN or inf at index {bad.tolist()} "
                             f"({', '.join(self.joint_names[i] for i in bad[:3])})")
        return s

    def describe(self) -> dict[str, Any]:
        return {"type": self.policy_type, "path": str(self.bundle.path), "cameras": self.cameras,
                "camera_shapes": self.camera_shapes, "stored_shapes": self.stored_shapes,
                "joint_names": self.joint_names, "rate_hz": self.rate_hz,
                "image_size": self.image_size, "options": self.options(),
                "runtime": dataclasses.asdict(self.runtime)}

    # -- internals -------------------------------------------------------------------------
    def _prepare(self, cam: str, image: Any, channel_order: str) -> np.ndarray:
        if not isinstance(image, np.ndarray):
            raise ValueError(f"camera {cam!r}: image must be a numpy array, got {type(image).__name__}")
        if image.dtype != np.uint8:
            raise ValueError(f"camera {cam!r}: image dtype {image.dtype}, expected uint8 (0-255)")
        raw, stored = self.camera_shapes[cam], self.stored_shapes[cam]
        if channel_order == "BGR" and image.ndim == 3:
            image = image[..., ::-1]
        if self.runtime.backend == "torch" and not (image.flags.writeable and image.flags.c_contiguous):
            image = np.array(image)  # torch.from_numpy wants a writable, contiguous array
        if image.shape == (*stored, 3):
            return image[None]
        if image.shape == (*raw, 3):
            return self._crop_resize(image[None], self._crops[cam], stored)
        raise ValueError(f"camera {cam!r}: image shape {tuple(image.shape)} is neither the raw camera "
                         f"size {(*raw, 3)} nor the dataset's stored size {(*stored, 3)}")


def __getattr__(name: str) -> Any:
    """The torch-side names once exported from here, imported (with torch) only when asked for."""
    if name in ("ARCHITECTURES", "build_architecture", "fold_batchnorm"):
        from holodex_cli.runtime import architectures

        return getattr(architectures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
