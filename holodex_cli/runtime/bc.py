"""The BC policy type: a behaviour-cloning head on the encoder's features (BC and BC-Rep).

Bundle files beside the common encoder: ``bc/head.pt2``, a ``torch.export`` program mapping
``(features (N, cameras * F), state (N, D))`` float32 to the action in joint units (the head's
feature/state/action normalisation is inside it), and ``bc/head.pt``, its state dict for
reference. The base class prepares images and runs the encoder exactly as for VINN, so both
types see the same pixels. Imports numpy and torch only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from holodex_cli.runtime.base import Policy
from holodex_cli.runtime.bundle import BundleError

HEAD_PROGRAM = "bc/head.pt2"
HEAD_STATE = "bc/head.pt"


class BCPolicy(Policy):
    policy_type = "bc"
    option_names = ()  # nothing to override: a BC head has no inference-time knobs

    def _configure(self, manifest: dict[str, Any], overrides: dict[str, Any]) -> None:
        b = manifest.get("bc")
        if not isinstance(b, dict) or "head" not in b:
            raise BundleError("manifest has no bc.head; re-export the bundle", path=self.bundle.path)
        path = self.bundle.file(b["head"])
        try:
            self._head = torch.export.load(str(path)).module()
        except Exception as e:  # noqa: BLE001 - any failure here means an unusable bundle
            raise BundleError(f"cannot load the exported BC head ({e.__class__.__name__}: {e}); it was "
                              f"exported with torch {manifest['encoder'].get('torch_version')}, this "
                              f"is torch {torch.__version__}", path=path) from None
        if int(b["input_dim"]) != self.embedding_dim:
            raise BundleError(f"BC head takes {b['input_dim']}-d features but the encoder gives "
                              f"{self.embedding_dim}; re-export", path=self.bundle.path)
        self.bc_variant = str(b.get("variant", "bc"))  # "bc" or "bc-rep"
        self.use_state = bool(b.get("use_state", False))
        self.k_ahead = int(b.get("k_ahead", 1))
        self._last: list[dict[str, Any]] = []

    def act_on_embedding(self, embedding: np.ndarray, state: np.ndarray) -> np.ndarray:
        f = torch.from_numpy(np.ascontiguousarray(embedding, dtype=np.float32)).reshape(1, -1)
        s = torch.from_numpy(np.ascontiguousarray(state, dtype=np.float32)).reshape(1, -1)
        with torch.inference_mode():
            action = self._head(f, s)[0].double().numpy()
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
