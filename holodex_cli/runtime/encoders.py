"""The runtime's two inference backends: ONNX Runtime (no torch) and torch.

``Policy.load(path, backend=...)``: ``"onnx"`` runs the bundle's ONNX graphs with ONNX Runtime
and prepares images in numpy (``holodex_cli.runtime.preprocess``), so the process never imports
torch; ``"torch"`` rebuilds the encoder in code and loads its bare weights
(``holodex_cli.runtime.architectures``, ``weights_only``); ``"auto"`` (default) is ``"onnx"``
when ONNX Runtime is installed and the bundle carries ONNX (format 3), else ``"torch"``.

Both encoders take the prepared frames, one (H, W, 3) uint8 RGB array at the dataset's stored
size per camera, and return the (E,) float32 embedding (cameras concatenated). An ONNX file is
data (a protobuf graph of standard operators), read from bytes after the bundle's hash check,
so nothing in it runs as Python and it cannot point ONNX Runtime at files outside the bundle.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from holodex_cli.bundle.format import ENCODER_STATE, Bundle, BundleError
from holodex_cli.extras import install_hint

BACKENDS = ("auto", "onnx", "torch")


def onnxruntime_available() -> bool:
    return importlib.util.find_spec("onnxruntime") is not None


def choose_backend(requested: str, bundle: Bundle, onnx_files: Sequence[str | None]) -> str:
    """The backend to use: ``requested`` unless "auto"; BundleError when "onnx" cannot be had."""
    has_onnx = all(onnx_files)  # named; Bundle.file checks each is a hashed file inside
    if requested == "auto":
        return "onnx" if has_onnx and onnxruntime_available() else "torch"
    if requested == "onnx":
        if not has_onnx:
            raise BundleError("has no ONNX encoder (exported before format 3); re-export it with "
                              "this version, or load it with backend='torch'", path=bundle.path)
        if not onnxruntime_available():
            raise ValueError(f"backend='onnx' needs ONNX Runtime: {install_hint('deploy')} "
                             "(or onnxruntime), or use backend='torch'")
    return requested


def onnx_session(path: Path, threads: int):
    """An ONNX Runtime CPU session over the file's bytes, ``threads`` intra-op threads.

    ORT_ENABLE_ALL lays ResNet-style graphs out in MLAS' blocked NCHWc format with BatchNorm,
    ReLU and residual adds fused into each convolution (a profile of ResNet-18 at 128 px shows
    20 fused Conv nodes and nothing else of note), so the convolutions are the time. Measured
    interleaved on one core: the EXTENDED / LAYOUT / BASIC levels, spinning off, no memory
    pattern, denormals as zero, a static-batch or BatchNorm-folded export: none faster.
    """
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(path.read_bytes(), sess_options=opts,
                                    providers=["CPUExecutionProvider"])
    except Exception as e:  # noqa: BLE001 - not a valid ONNX graph of standard operators
        raise BundleError(f"cannot load the ONNX graph ({e.__class__.__name__}: "
                          f"{str(e).splitlines()[0][:200] if str(e) else ''}); re-export",
                          path=path) from None


class OnnxEncoder:
    """``encoder.onnx``: float32 (N, 3, S, S) normalised RGB -> (N, F) features."""

    backend = "onnx"

    def __init__(self, bundle: Bundle, enc: dict[str, Any], threads: int, graph: str | None = None):
        from holodex_cli.runtime import preprocess

        self._prep = preprocess.to_model_input
        self.image_size, self.mean, self.std = int(enc["image_size"]), enc["mean"], enc["std"]
        bundle.file(enc.get("state_dict", ENCODER_STATE))  # unused here, but must be a bundle file
        self.graph = graph or enc["onnx"]  # the float graph, or encoder.onnx_int8
        self.session = onnx_session(bundle.file(self.graph), threads)
        self._input = self.session.get_inputs()[0].name

    def model_input(self, frames: list[np.ndarray]) -> np.ndarray:
        parts = [self._prep(f[None], self.image_size, self.mean, self.std) for f in frames]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def embed(self, frames: list[np.ndarray]) -> np.ndarray:
        out = self.session.run(None, {self._input: self.model_input(frames)})[0]
        return np.ascontiguousarray(out, dtype=np.float32).reshape(-1)


class TorchEncoder:
    """The architecture named by ``encoder.arch``, rebuilt in code, with the bundle's bare
    weights loaded strictly through ``torch.load(weights_only=True)``: tensors only, nothing
    in the bundle is executed (the torch.export program is not loaded)."""

    backend = "torch"

    def __init__(self, bundle: Bundle, enc: dict[str, Any], threads: int, channels_last: bool):
        import torch

        from holodex_cli.imageops import to_model_input
        from holodex_cli.runtime.architectures import build_architecture, fold_batchnorm, load_weights

        self.torch, self._prep = torch, to_model_input
        torch.set_num_threads(int(threads))
        self.image_size, self.mean, self.std = int(enc["image_size"]), enc["mean"], enc["std"]
        self.channels_last = channels_last
        net = build_architecture(enc.get("arch"), bundle.path, enc.get("input_stage", "rgb"))
        path = bundle.file(enc.get("state_dict", ENCODER_STATE))
        load_weights(net, path, "encoder", f"{enc.get('arch')} backbone")
        net = fold_batchnorm(net.eval())
        if channels_last:
            net = net.to(memory_format=torch.channels_last)
        self.net = net

    def model_input(self, frames: list[np.ndarray]):
        torch = self.torch
        parts = [self._prep(torch.from_numpy(f[None]), self.image_size, self.mean, self.std)
                 for f in frames]
        x = parts[0] if len(parts) == 1 else torch.cat(parts)
        return x.contiguous(memory_format=torch.channels_last) if self.channels_last else x

    def embed(self, frames: list[np.ndarray]) -> np.ndarray:
        with self.torch.inference_mode():
            feats = self.net(self.model_input(frames))
        return feats.float().reshape(-1).numpy()
