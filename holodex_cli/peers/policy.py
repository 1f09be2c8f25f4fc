"""A LeRobot pretrained-model folder (ACT, Diffusion Policy) as a ``PolicyLike`` for the sim.

Observations are built as the policy was trained: each camera's frame resized to the policy's
image size with the resize the export used, as float [0, 1] CHW under
``observation.images.<camera>``, the joint state in the training joint order under
``observation.state``; the saved pre-processor normalises them and the post-processor takes the
action back to joint units (raw values into ``select_action`` would be the classic bug).
``reset()`` clears the policy's action and observation queues; ``act`` is called every tick, as
Diffusion Policy's observation queue needs. The action is an absolute joint target, returned as
``target - state`` (what the sim adds to the state).

What holodex needs beside lerobot's files comes from ``holodex.json`` (written by ``train-policy``)
or, for a folder that ``lerobot-train`` wrote on a holodex export, from that dataset's
``meta/holodex.json`` found through the folder's ``train_config.json``. Loading never runs code
from the folder: weights are safetensors, configs JSON, and a processor step must name one of
lerobot's registered steps (a step given by a Python import path is refused).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from holodex_cli.errors import InputError, UsageError

PEER_TYPES = ("act", "diffusion")
_PROCESSORS = ("policy_preprocessor.json", "policy_postprocessor.json")


def is_lerobot_policy_dir(path: str | os.PathLike) -> bool:
    p = Path(path)
    return p.is_dir() and (p / "config.json").is_file() and (p / "model.safetensors").is_file()


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"not a LeRobot policy folder: {path.name} is missing ({what})",
                         path=path.parent) from None
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"unreadable {what}: {e}", path=path) from None
    if not isinstance(data, dict):
        raise InputError(f"unreadable {what}: not a JSON object", path=path)
    return data


def check_folder(path: Path) -> dict[str, Any]:
    """The folder's policy config, checked without lerobot: a peer type, safe processors."""
    cfg = _read_json(path / "config.json", "policy config")
    kind = cfg.get("type")
    if kind not in PEER_TYPES:
        raise InputError(f"policy type {kind!r} is not one holodex runs (it runs {', '.join(PEER_TYPES)})",
                         path=path / "config.json")
    for name in _PROCESSORS:
        pipe = _read_json(path / name, "processor")
        steps = pipe.get("steps")
        if not isinstance(steps, list):
            raise InputError("processor without a list of steps", path=path / name)
        for i, step in enumerate(steps):
            if not isinstance(step, dict) or not isinstance(step.get("registry_name"), str) or "class" in step:
                raise InputError(f"processor step {i} is not one of lerobot's registered steps (a step "
                                 "named by a Python import path would run code from the folder; it is "
                                 "not loaded)", path=path / name)
            state = step.get("state_file")
            if state is not None and (not isinstance(state, str) or not state.endswith(".safetensors")
                                      or Path(state).name != state):
                raise InputError(f"processor step {i}: state file {state!r} is not a safetensors file "
                                 "beside it", path=path / name)
    return cfg


def holodex_meta(path: Path) -> dict[str, Any]:
    """Cameras, stored shapes, image size, joints, rate and action of a peer folder."""
    own = path / "holodex.json"
    if own.is_file():
        return _read_json(own, "holodex.json")
    train = path / "train_config.json"  # lerobot-train's copy of its config, beside the weights
    if train.is_file():
        root = ((_read_json(train, "train config").get("dataset") or {}).get("root"))
        if root and (Path(root) / "meta" / "holodex.json").is_file():
            ds_meta = _read_json(Path(root) / "meta" / "holodex.json", "dataset metadata")
            info = _read_json(Path(root) / "meta" / "info.json", "dataset info")
            cams = list(ds_meta.get("cameras") or [])
            shapes = {c: list(info["features"][f"observation.images.{c}"]["shape"][:2]) for c in cams}
            action = ds_meta.get("action", "next")
            if action not in ("next", "command"):
                raise InputError(f"the policy was trained on action {action!r}; holodex runs policies "
                                 "whose action is an absolute joint target (next or command)", path=root)
            return {"cameras": cams, "camera_shapes": shapes,
                    "image_size": ds_meta.get("image_size") or max(max(s) for s in shapes.values()),
                    "joint_names": list(ds_meta.get("joint_names") or []),
                    "rate_hz": float(ds_meta.get("fps") or ds_meta.get("hz")), "action": action,
                    "dataset": str(ds_meta.get("source") or "")}
    raise InputError("a LeRobot policy folder without holodex.json (from holodex train-policy) nor "
                     "train_config.json naming a holodex-exported dataset: holodex cannot tell its "
                     "cameras and joints", path=path)


class LeRobotPolicy:
    """``holodex_cli.policy.PolicyLike`` over a LeRobot ACT / Diffusion Policy folder."""

    def __init__(self, path: str | os.PathLike, device: str = "cpu"):
        self.path = Path(path)
        if not is_lerobot_policy_dir(self.path):
            raise InputError("not a LeRobot policy folder (config.json and model.safetensors)",
                             path=self.path)
        check_folder(self.path)
        meta = holodex_meta(self.path)
        self.meta = meta
        self.name = f"{meta.get('policy') or 'lerobot'}:{self.path}"
        self.cameras = list(meta["cameras"])
        self.camera_shapes = {c: tuple(int(v) for v in meta["camera_shapes"][c]) for c in self.cameras}
        self.image_size = int(meta["image_size"])
        self.joint_names = list(meta["joint_names"])
        self.rate_hz = float(meta["rate_hz"])
        manifest = self.path / "manifest.json"
        src = {}
        if manifest.is_file():
            src = ((_read_json(manifest, "manifest").get("source") or {}).get("inputs") or {}).get("dataset") or {}
        self.dataset_path = src.get("path") or meta.get("dataset") or None

        from holodex_cli.peers.train import import_lerobot_policies

        factory = import_lerobot_policies()
        import torch
        from lerobot.configs.policies import PreTrainedConfig

        self._torch = torch
        cfg = PreTrainedConfig.from_pretrained(str(self.path))
        cfg.device = device
        cfg.pretrained_path = str(self.path)
        # lerobot prints "Loading weights from local directory" on stdout, where a --json command
        # prints its one document: its chatter goes to stderr
        with contextlib.redirect_stdout(sys.stderr):
            self.policy = factory.get_policy_class(cfg.type).from_pretrained(str(self.path), config=cfg)
            self.policy.eval()
            self.pre, self.post = factory.make_pre_post_processors(
                cfg, pretrained_path=str(self.path),
                preprocessor_overrides={"device_processor": {"device": device}})
        features = cfg.input_features
        for cam in self.cameras:
            key = f"observation.images.{cam}"
            if key not in features:
                raise InputError(f"the policy has no input {key}; its inputs are {', '.join(features)}",
                                 path=self.path / "config.json")
            shape = tuple(features[key].shape)
            if shape[1:] != (self.image_size, self.image_size):
                raise InputError(f"input {key} is {shape}, holodex.json says {self.image_size} px",
                                 path=self.path / "config.json")
        state_dim = tuple(features["observation.state"].shape) if "observation.state" in features else None
        if state_dim != (len(self.joint_names),):
            raise InputError(f"the policy's state input is {state_dim}, its joints are "
                             f"{len(self.joint_names)}", path=self.path / "config.json")

    def reset(self) -> None:
        self.policy.reset()

    def explain(self) -> list[dict[str, Any]]:
        return []

    def act(self, images: Mapping[str, np.ndarray], state: np.ndarray) -> np.ndarray:
        torch = self._torch
        from holodex_cli.imageops import crop_resize

        state = np.asarray(state, dtype=np.float32)
        if state.shape != (len(self.joint_names),):
            raise UsageError(f"state of shape {state.shape}; the policy takes {len(self.joint_names)} joints")
        obs: dict[str, Any] = {"observation.state": torch.from_numpy(state.copy())}
        for cam in self.cameras:
            frame = np.asarray(images[cam])
            if frame.shape[:2] != (self.image_size, self.image_size):
                frame = crop_resize(frame[None], size=self.image_size)[0]
            obs[f"observation.images.{cam}"] = torch.from_numpy(
                np.array(frame, dtype=np.uint8)).permute(2, 0, 1).float() / 255.0
        with torch.no_grad():
            action = self.post(self.policy.select_action(self.pre(obs)))
        target = np.asarray(action.detach().cpu().float().numpy(), dtype=np.float64).reshape(-1)
        return target - state.astype(np.float64)
