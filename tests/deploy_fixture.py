"""A bundle, its dataset and the actions the full install computes, for the torch-free install's
tests (``tests/test_deploy_install.py``). CI writes it with the full venv and runs the
tests in a venv made by ``pip install ".[deploy,serve]"``, which has no torch to make one:

    python -m tests.deploy_fixture OUT
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROWS = [0, 5, 9, 15]


def write_fixture(out: Path) -> Path:
    from holodex_cli.runtime import Policy
    from tests.knn.helpers import make_bundle
    from tests.synthetic import make_dataset

    out.mkdir(parents=True, exist_ok=True)
    ds = make_dataset(out / "ds", episodes=2, frames=8)
    bundle = make_bundle(out / "build", ds)
    images = np.array(ds.images("cam_1")[ROWS])
    states = np.array(ds.states[ROWS])
    np.savez(out / "frames.npz", images=images, states=states)
    policy = Policy.load(bundle, backend="onnx")
    actions = [policy.act({"cam_1": im}, s).tolist() for im, s in zip(images, states)]
    (out / "expected.json").write_text(json.dumps({"bundle": str(bundle), "dataset": str(ds.path),
                                                   "actions": actions}))
    return out


if __name__ == "__main__":
    print(write_fixture(Path(sys.argv[1])))
