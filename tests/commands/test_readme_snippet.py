"""The README's runtime snippet runs as written against a bundle with the bundled sample's
cameras (issue 29: it used cam_1 where data_samples/sim_spin has cam_2 and cam_3)."""

import json
import re
from pathlib import Path

import numpy as np

from tests.knn.helpers import make_bundle, make_encoder
from tests.synthetic import make_dataset

ROOT = Path(__file__).resolve().parents[2]


def _snippet() -> str:
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    return next(b for b in blocks if 'Policy.load("POLICY"' in b)


def test_the_snippet_names_the_sample_cameras_and_runs(tmp_path):
    sample = json.loads((ROOT / "data_samples" / "sim_spin" / "manifest.json").read_text())
    cameras = sample["config"]["cameras"]
    code = _snippet()
    assert sorted(set(re.findall(r'"(cam_\d+)"', code))) == sorted(cameras)

    ds = make_dataset(tmp_path / "ds", episodes=2, frames=8, cameras=tuple(cameras))
    make_encoder(tmp_path / "policy_encoder", ds, cameras=tuple(cameras))
    bundle = make_bundle(tmp_path, ds)
    frames = {f"{c}_rgb": np.asarray(ds.images(c)[3]) for c in cameras}
    names = {**frames, "state": np.asarray(ds.states[3], dtype=np.float64)}
    exec(code.replace('"POLICY"', repr(str(bundle))), names)
    assert names["policy"].cameras == cameras
    assert np.asarray(names["action"]).shape == (ds.states.shape[1],)
