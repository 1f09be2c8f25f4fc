"""The ablation study: which representation, which policy, how many demos (``holodex ablate``)."""

from holodex_cli.ablation.config import SweepConfig
from holodex_cli.ablation.runner import run_sweep
from holodex_cli.ablation.store import SweepResults, load_sweep, merge_sweeps

__all__ = ["SweepConfig", "SweepResults", "load_sweep", "merge_sweeps", "run_sweep"]
