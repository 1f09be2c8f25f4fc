"""The BC policy type: a behaviour-cloning head on the encoder's features (BC and BC-Rep).

Bundle files beside the common encoder: ``bc/head.onnx`` (format 3), the head as an ONNX graph
("features", "state" -> "action"; a head without the state term has no "state" input), which
the ONNX backend runs; ``bc/head.pt``, the head's bare state dict (the MLP
plus its feature/state/action normalisation buffers), which the torch backend loads with
``torch.load(weights_only=True)`` into the head it rebuilds here from the manifest
(``bc.input_dim``, ``bc.state_dim``, ``bc.hidden_dim``, ``bc.num_layers``, ``bc.use_state``);
and ``bc/head.pt2``, a ``torch.export`` program of the same head for other tools, which the
runtime never loads (``torch.export.load`` unpickles, which can run code from the file).
The base class prepares images and runs the encoder exactly as for VINN, so both types see the
same pixels. Imports numpy (and torch with the torch backend) only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from holodex_cli.bundle.format import BundleError
from holodex_cli.runtime.base import Policy
from holodex_cli.runtime.encoders import onnx_session


def _head_shape(manifest: dict[str, Any]) -> tuple[int, int]:
    """(hidden_dim, num_layers) from ``bc``, else from the training config (older bundles)."""
    b, config = manifest["bc"], manifest.get("config") or {}
    return (int(b.get("hidden_dim", config.get("hidden_dim", 256))),
            int(b.get("num_layers", config.get("num_layers", 2))))


class BCPolicy(Policy):
    policy_type = "bc"
    option_names = ()  # nothing to override: a BC head has no inference-time knobs

    def _onnx_files(self, manifest: dict[str, Any]) -> list[str | None]:
        b = manifest.get("bc")
        return [*super()._onnx_files(manifest), b.get("onnx") if isinstance(b, dict) else None]

    def _configure(self, manifest: dict[str, Any], overrides: dict[str, Any]) -> None:
        b = manifest.get("bc")
        if not isinstance(b, dict) or "head_state" not in b:
            raise BundleError("manifest has no bc.head_state; re-export the bundle",
                              path=self.bundle.path)
        if int(b["input_dim"]) != self.embedding_dim:
            raise BundleError(f"BC head takes {b['input_dim']}-d features but the encoder gives "
                              f"{self.embedding_dim}; re-export", path=self.bundle.path)
        self.bc_variant = str(b.get("variant", "bc"))  # "bc" or "bc-rep"
        self.use_state = bool(b.get("use_state", False))
        self.k_ahead = int(b.get("k_ahead", 1))
        if self.runtime.backend == "onnx":
            self.bundle.file(b["head_state"])  # unused here, but must be a bundle file
            self._session = onnx_session(self.bundle.file(b["onnx"]), self.runtime.threads)
            self._inputs = {i.name for i in self._session.get_inputs()}
        else:
            self._head = self._torch_head(manifest, b)
        self._last: list[dict[str, Any]] = []

    def _torch_head(self, manifest: dict[str, Any], b: dict[str, Any]):
        from holodex_cli.runtime.architectures import BCHeadModule, load_weights

        hidden, layers = _head_shape(manifest)
        head = BCHeadModule(int(b["input_dim"]), int(b.get("state_dim", len(self.joint_names))),
                            hidden, layers, self.use_state)
        path = self.bundle.file(b["head_state"])  # inside the bundle and hashed, else BundleError
        load_weights(head, path, "BC head", "head")
        return head.eval()

    def _head_action(self, embedding: np.ndarray, state: np.ndarray) -> np.ndarray:
        f = np.ascontiguousarray(embedding, dtype=np.float32).reshape(1, -1)
        s = np.ascontiguousarray(state, dtype=np.float32).reshape(1, -1)
        if self.runtime.backend == "onnx":
            feeds = {k: v for k, v in (("features", f), ("state", s)) if k in self._inputs}
            return self._session.run(None, feeds)[0][0].astype(np.float64)
        import torch

        with torch.inference_mode():
            return self._head(torch.from_numpy(f), torch.from_numpy(s))[0].double().numpy()

    def act_on_embedding(self, embedding: np.ndarray, state: np.ndarray) -> np.ndarray:
        action = self._head_action(embedding, state)
        self._last = [{"policy": "bc", "variant": self.bc_variant,
                       "encoder_algo": self.bundle.manifest["encoder"].get("algo"),
                       "feature_norm": float(np.linalg.norm(embedding)),
                       "action_norm": float(np.linalg.norm(action)), "used_state": self.use_state}]
        return action

    def explain(self) -> list[dict[str, Any]]:
        """BC has no neighbours to show: the variant, its encoder and the sizes behind the action."""
        return [dict(d) for d in self._last]

    def reset(self) -> None:
        self._last = []

    def options(self) -> dict[str, Any]:
        return {"variant": self.bc_variant, "use_state": self.use_state, "k_ahead": self.k_ahead}
