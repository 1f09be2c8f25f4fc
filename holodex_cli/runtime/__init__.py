"""The thin runtime: load a policy bundle and compute actions at control rate.

    from holodex_cli.runtime import Policy
    policy = Policy.load("policy/", k=1)            # export-time options can be overridden
    action = policy.act({"cam_1": rgb_uint8}, state) # robot moves towards state + action
    policy.explain()                                 # neighbours behind that action
    policy.reset()                                   # before a new episode

Imports numpy, torch and faiss only (no typer, rich, mcap, OpenCV or torchvision).
"""

from holodex_cli.runtime.base import POLICY_TYPES, Policy, RuntimeOptions
from holodex_cli.runtime.bundle import BundleError, BundleIntegrityError, read_bundle

load = Policy.load

__all__ = ["Policy", "RuntimeOptions", "POLICY_TYPES", "BundleError", "BundleIntegrityError",
           "read_bundle", "load"]
