"""The thin runtime: load a policy bundle and compute actions at control rate.

    from holodex_cli.runtime import Policy
    policy = Policy.load("policy/", k=1)            # export-time options can be overridden
    action = policy.act({"cam_1": rgb_uint8}, state) # robot moves towards state + action
    policy.explain()                                 # neighbours behind that action
    policy.reset()                                   # before a new episode
    Policy.load("policy/", backend="onnx")           # ONNX Runtime, no torch (default "auto")

Imports numpy, faiss and ONNX Runtime, or torch with ``backend="torch"`` (never typer, rich,
mcap, OpenCV or torchvision). ``PolicyClient`` talks to ``holodex serve`` instead.
"""

from holodex_cli.bundle.format import BundleError, BundleIntegrityError, read_bundle
from holodex_cli.runtime.base import POLICY_TYPES, Policy, RuntimeOptions

load = Policy.load

__all__ = ["Policy", "RuntimeOptions", "POLICY_TYPES", "BundleError", "BundleIntegrityError",
           "read_bundle", "load", "PolicyClient", "PolicyTimeout"]


def __getattr__(name: str):
    """``PolicyClient`` / ``PolicyTimeout`` import pyzmq, so only when asked for."""
    if name in ("PolicyClient", "PolicyTimeout"):
        from holodex_cli.runtime import client

        return getattr(client, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
