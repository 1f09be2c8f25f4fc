import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from holodex_cli.models.bc import BCConfig, bc_data, predict_bc, train_bc
from tests.bc_bundles import export_bc
from tests.synthetic import make_dataset

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bc")
    ds = make_dataset(tmp / "ds", episodes=2, frames=10, size=32, state_dim=4)
    data = bc_data(ds, ds.rows(), ["cam_1"])
    model = train_bc(data, BCConfig(arch="small", image_size=32, steps=5, batch_size=8,
                                    use_state=True))
    export_bc(model, ds, tmp / "policy")
    return ds, data, model, tmp / "policy"


def test_bc_bundle_acts_like_the_trained_model(trained):
    from holodex_cli.runtime import Policy

    ds, data, model, path = trained
    policy = Policy.load(path)
    assert policy.policy_type == "bc" and policy.cameras == ["cam_1"]
    assert policy.joint_names == ds.joint_names and policy.rate_hz == ds.hz
    want = predict_bc(model, data.images, data.states)
    for row in (0, 7, 13):
        got = policy.act({"cam_1": np.asarray(ds.images("cam_1")[row])}, ds.states[row])
        np.testing.assert_allclose(got, want[row], rtol=1e-4, atol=1e-5)
    assert policy.explain()[0]["variant"] == "bc" and policy.explain()[0]["used_state"]
    with pytest.raises(ValueError, match="state must have shape"):
        policy.act({"cam_1": np.asarray(ds.images("cam_1")[0])}, np.zeros(3))


def test_bc_bundle_loads_in_a_fresh_process_without_torchvision(trained):
    ds, _, _, path = trained
    code = f"""
import sys, json, numpy as np
from holodex_cli.runtime import Policy
p = Policy.load({str(path)!r})
a = p.act({{"cam_1": np.zeros((32, 32, 3), np.uint8)}}, np.zeros(4))
print(json.dumps({{"shape": list(a.shape), "torchvision": "torchvision" in sys.modules}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                         check=True)
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info == {"shape": [4], "torchvision": False}


def test_altered_bc_bundle_fails_its_hash_check(trained, tmp_path):
    import shutil

    from holodex_cli.errors import IntegrityError
    from holodex_cli.runtime import Policy

    _, _, _, path = trained
    copy = tmp_path / "policy"
    shutil.copytree(path, copy)
    with open(copy / "bc" / "head.pt", "ab") as f:
        f.write(b"x")
    with pytest.raises(IntegrityError, match="bc/head.pt"):
        Policy.load(copy)
