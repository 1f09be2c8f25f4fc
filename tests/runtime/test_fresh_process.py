"""The bundle in a fresh process, with nothing but the bundle: round trip and import footprint,
per backend (the ONNX backend never imports torch)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from holodex_cli.runtime import Policy
from tests.knn.helpers import make_bundle
from tests.synthetic import make_dataset

REPO = Path(__file__).resolve().parents[2]
FORBIDDEN = ("typer", "rich", "click", "mcap", "mcap_ros2", "cv2", "torchvision", "PIL", "matplotlib",
             "mujoco", "holodex_cli.io", "holodex_cli.models", "holodex_cli.commands", "holodex_cli.cli",
             "holodex_cli.knn", "holodex_cli.ablation", "holodex_cli.sim", "holodex_cli.bundle.vinn",
             "holodex_cli.bundle.bc", "holodex_cli.bundle.encoder", "holodex_cli.bundle.onnx_export")

SCRIPT = """
import json, sys
import numpy as np, faiss
bundle, frames, backend = sys.argv[1], np.load(sys.argv[2]), sys.argv[3]
# what numpy, faiss and the backend's library bring on their own
faiss.read_index(bundle + "/index/index.faiss")
if backend == "torch":
    import torch
    torch.export.load(bundle + "/encoder/encoder.pt2").module()(torch.zeros(1, 3, 32, 32))
else:
    import onnxruntime
    onnxruntime.InferenceSession(bundle + "/encoder/encoder.onnx", providers=["CPUExecutionProvider"])
before = set(sys.modules)
from holodex_cli.runtime import Policy
p = Policy.load(bundle, k=1, weighting="nearest", backend=backend)
actions, rows = [], []
for img, state in zip(frames["images"], frames["states"]):
    actions.append(p.act({"cam_1": img}, state).tolist())
    rows.append(p.explain()[0]["row"])
added = sorted(set(sys.modules) - before)
threads = sys.modules["torch"].get_num_threads() if "torch" in sys.modules else None
print(json.dumps({"actions": actions, "rows": rows, "added": added, "all": sorted(sys.modules),
                  "threads": threads, "backend": p.runtime.backend}))
"""
LIBRARIES = {"torch": "torch", "onnx": "onnxruntime"}


@pytest.fixture(scope="module", params=["onnx", "torch"])
def moved_bundle(tmp_path_factory, request):
    """A bundle copied away from its dataset, index and encoder, which are then deleted."""
    root = tmp_path_factory.mktemp("fresh")
    ds = make_dataset(root / "build" / "ds", episodes=2, frames=8)
    path = make_bundle(root / "build", ds)
    rows = np.array([0, 5, 9, 15])
    np.savez(root / "frames.npz", images=np.array(ds.images("cam_1")[rows]), states=np.array(ds.states[rows]))
    want = [(ds.states[ds.next_indices()[r]].astype(np.float64) - ds.states[r]).tolist() for r in rows]
    in_process = Policy.load(path, k=1, weighting="nearest", backend=request.param)
    local = [in_process.act({"cam_1": np.array(ds.images("cam_1")[r])}, ds.states[r]).tolist() for r in rows]
    shutil.copytree(path, root / "elsewhere" / "policy")
    shutil.rmtree(root / "build")
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(root / "elsewhere" / "policy"),
                          str(root / "frames.npz"), request.param], capture_output=True, text=True, cwd=REPO,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["backend"] == request.param
    return info, want, local, rows


def test_round_trip_in_a_fresh_process(moved_bundle):
    info, want, local, rows = moved_bundle
    assert info["actions"] == local  # bit-identical to the in-process policy
    for a, w, r, got in zip(info["actions"], want, rows, info["rows"]):
        if got == r:  # itself (not a duplicate image elsewhere): exactly s_{t+k} - s_t
            assert a == w
    if info["backend"] == "torch":
        assert info["threads"] == 1  # set explicitly at load


def test_runtime_imports_numpy_faiss_and_its_backend_only(moved_bundle):
    info = moved_bundle[0]
    loaded = set(info["all"])
    forbidden = FORBIDDEN + (("torch",) if info["backend"] == "onnx" else ())
    for name in forbidden:
        assert not any(m == name or m.startswith(name + ".") for m in loaded), name
    stdlib = set(sys.stdlib_module_names)
    allowed = {"holodex_cli", "numpy", "faiss", LIBRARIES[info["backend"]]}
    foreign = sorted({m.split(".")[0] for m in info["added"]} - stdlib - allowed)
    assert foreign == [], foreign
