"""Torch modules -> the ONNX graphs a policy bundle carries, checked with ONNX Runtime.

The legacy exporter (``torch.onnx.export(..., dynamo=False)``, opset ``bundle.ONNX_OPSET``,
dynamic batch) handles these CNNs and MLPs; the one operator it refuses, an adaptive average
pool whose output does not divide its input (``small-spatial`` at most image sizes), is
replaced for the export by the same bins written as slices and means (the encoder's input size
is fixed per bundle). Every graph is run with ONNX Runtime on check inputs and must equal eager
torch within 1e-4 of the output's scale, else ``OnnxExportError``; exporters then write the
bundle without that graph (it loads with the torch backend) and say why in the manifest.
"""

from __future__ import annotations

import copy
import io
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from holodex_cli.bundle import format as fmt

log = logging.getLogger(__name__)


class OnnxExportError(RuntimeError):
    """The model could not be written as ONNX, or ONNX Runtime's output differs from torch's."""


class _BinnedAvgPool(nn.Module):
    """``AdaptiveAvgPool2d`` for one known input size, as slices and means (which ONNX has)."""

    def __init__(self, out_hw: tuple[int, int], in_hw: tuple[int, int]):
        super().__init__()
        self.out_hw, self.in_hw = out_hw, in_hw

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        (oh, ow), (ih, iw) = self.out_hw, self.in_hw
        bins_h = [((i * ih) // oh, -(-((i + 1) * ih) // oh)) for i in range(oh)]
        bins_w = [((j * iw) // ow, -(-((j + 1) * iw) // ow)) for j in range(ow)]
        rows = [torch.stack([x[:, :, h0:h1, w0:w1].mean(dim=(2, 3)) for w0, w1 in bins_w], dim=-1)
                for h0, h1 in bins_h]
        return torch.stack(rows, dim=-2)


def _pair(size: Any, like: tuple[int, int]) -> tuple[int, int]:
    size = (size, size) if isinstance(size, int) else tuple(size)
    return tuple(int(s if s is not None else d) for s, d in zip(size, like))  # type: ignore[return-value]


def exportable(model: nn.Module, image_size: int) -> nn.Module:
    """An eval copy of ``model`` whose non-dividing adaptive pools are binned explicitly."""
    model = copy.deepcopy(model).cpu().eval()
    seen: dict[str, tuple[int, int]] = {}
    hooks = [m.register_forward_hook(lambda mod, args, out, name=name: seen.__setitem__(
                 name, tuple(args[0].shape[-2:])))
             for name, m in model.named_modules() if isinstance(m, nn.AdaptiveAvgPool2d)]
    with torch.no_grad():
        model(torch.zeros(1, 3, image_size, image_size))
    for h in hooks:
        h.remove()
    for name, in_hw in seen.items():
        pool = model.get_submodule(name)
        out_hw = _pair(pool.output_size, in_hw)
        if all(i % o == 0 for i, o in zip(in_hw, out_hw)):
            continue  # the exporter handles these
        parent, _, attr = name.rpartition(".")
        setattr(model.get_submodule(parent) if parent else model, attr, _BinnedAvgPool(out_hw, in_hw))
    return model


def export_onnx(model: nn.Module, inputs: tuple[torch.Tensor, ...], path: str | Path, *,
                input_names: list[str], output_name: str, what: str,
                reference: nn.Module | None = None) -> dict[str, Any]:
    """Write ``model`` as ONNX and check it with ONNX Runtime against eager torch on ``inputs``
    (``reference``'s output when given: the model before ``exportable``)."""
    model = copy.deepcopy(model).cpu().eval()
    buf = io.BytesIO()
    axes = {n: {0: "batch"} for n in [*input_names, output_name]}
    try:
        import onnxruntime as ort

        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the legacy exporter's deprecation and tracer notes
            torch.onnx.export(model, inputs, buf, dynamo=False, opset_version=fmt.ONNX_OPSET,
                              input_names=input_names, output_names=[output_name],
                              dynamic_axes=axes, do_constant_folding=True)
            want = (reference.cpu().eval() if reference is not None else model)(*inputs).numpy()
        session = ort.InferenceSession(buf.getvalue(), providers=["CPUExecutionProvider"])
        used = {i.name for i in session.get_inputs()}  # an input the graph ignores is dropped
        got = session.run(None, {n: x.numpy() for n, x in zip(input_names, inputs) if n in used})[0]
    except Exception as e:  # noqa: BLE001 - exporter, missing package or ORT: no ONNX graph
        first = str(e).strip().splitlines()[0][:200] if str(e).strip() else ""
        raise OnnxExportError(f"the {what} cannot be written as ONNX ({e.__class__.__name__}: "
                              f"{first})") from None
    err = float(np.abs(got - want).max())
    scale = float(np.abs(want).max()) + 1e-6
    if not err <= 1e-4 * scale:
        raise OnnxExportError(f"the ONNX {what} differs from torch by {err:.3g} (scale {scale:.3g})")
    Path(path).write_bytes(buf.getvalue())
    return {"onnx_opset": fmt.ONNX_OPSET, "onnx_max_abs_error": err,
            "onnx_checked_on": int(inputs[0].shape[0])}


def export_encoder_onnx(backbone: nn.Module, image_size: int, path: str | Path,
                        check: torch.Tensor | None = None) -> dict[str, Any]:
    """The backbone as ONNX ("images" -> "features"), checked on ``check`` (else random)."""
    if check is None:
        check = torch.randn(4, 3, image_size, image_size, generator=torch.Generator().manual_seed(0))
    return export_onnx(exportable(backbone, image_size), (check.float().contiguous(),), path,
                       input_names=["images"], output_name="features", what="encoder",
                       reference=backbone)


def encoder_onnx_fields(backbone: nn.Module, image_size: int, path: Path,
                        check: torch.Tensor | None = None) -> dict[str, Any]:
    """Manifest ``encoder`` fields: the ONNX file and its check, or why there is none."""
    try:
        return {"onnx": fmt.ENCODER_ONNX, **export_encoder_onnx(backbone, image_size, path, check)}
    except OnnxExportError as e:
        log.warning("%s; the bundle gets no ONNX encoder and loads with the torch backend", e)
        return {"onnx_error": str(e)}


INT8_FORMAT = "QDQ"  # ONNX Runtime's static quantization: QuantizeLinear/DequantizeLinear pairs


def quantize_onnx_int8(src: str | Path, dst: str | Path, calibration: np.ndarray,
                       input_name: str = "images") -> dict[str, Any]:
    """A static int8 copy of the float ONNX graph ``src`` (weights per output channel, uint8
    activations with ranges from min/max over ``calibration``, one input row at a time), written
    to ``dst``. Checking what it does to the policy is the caller's job (``bundle.vinn``)."""
    import tempfile

    try:
        from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                              QuantType, quantize_static)
        from onnxruntime.quantization.shape_inference import quant_pre_process
    except ImportError as e:
        raise OnnxExportError(f"int8 quantization needs onnx and onnxruntime ({e})") from None
    rows = [np.ascontiguousarray(calibration[i:i + 1], dtype=np.float32)
            for i in range(len(calibration))]

    class _Reader(CalibrationDataReader):
        def __init__(self):
            self._it = iter(rows)

        def get_next(self):
            x = next(self._it, None)
            return None if x is None else {input_name: x}

    with tempfile.TemporaryDirectory(prefix="holodex_int8_") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pre = Path(tmp) / "pre.onnx"
        try:
            quant_pre_process(str(src), str(pre))  # shape inference + ORT's basic fusions
            quantize_static(str(pre), str(Path(tmp) / "int8.onnx"), _Reader(),
                            quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                            calibrate_method=CalibrationMethod.MinMax)
        except Exception as e:  # noqa: BLE001 - an operator or graph the quantizer refuses
            first = str(e).strip().splitlines()[0][:200] if str(e).strip() else ""
            raise OnnxExportError(f"the encoder cannot be quantized to int8 ({e.__class__.__name__}: "
                                  f"{first})") from None
        Path(dst).write_bytes((Path(tmp) / "int8.onnx").read_bytes())
    return {"int8_format": INT8_FORMAT, "int8_calibrated_on": len(rows),
            "int8_calibration": "minmax, weights per channel"}
