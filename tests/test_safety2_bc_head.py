"""A BC bundle's head is rebuilt in code and its weights read as tensors only (issue 11)."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from holodex_cli.artifacts import seal_manifest, sha256_file
from holodex_cli.models.bc import BCConfig, bc_data, predict_bc, train_bc
from tests.bc_bundles import export_bc
from holodex_cli.runtime import Policy
from holodex_cli.bundle.format import HEAD_PROGRAM, HEAD_STATE
from holodex_cli.bundle.format import BundleError
from tests.synthetic import make_dataset


def _plant(path: str) -> dict:
    Path(path).write_text("code from the file ran")
    return {}


class Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (_plant, (self.marker,))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bc2")
    ds = make_dataset(tmp / "ds", episodes=2, frames=10, size=32, state_dim=4)
    data = bc_data(ds, ds.rows(), ["cam_1"])
    model = train_bc(data, BCConfig(arch="small", image_size=32, steps=5, batch_size=8,
                                    use_state=True, hidden_dim=24, num_layers=3))
    export_bc(model, ds, tmp / "policy")
    return ds, data, model, tmp / "policy"


@pytest.fixture
def copy(trained, tmp_path):
    shutil.copytree(trained[3], tmp_path / "policy")
    return tmp_path / "policy"


def _frame(ds, row):
    return {"cam_1": np.asarray(ds.images("cam_1")[row])}


def _rehash(path: Path, change=lambda m: None) -> None:
    m = json.loads((path / "manifest.json").read_text())
    change(m)
    for rel in m["files"]:
        m["files"][rel] = sha256_file(path / rel)
    (path / "manifest.json").write_text(json.dumps(m))
    seal_manifest(path)


def test_bc_manifest_names_the_weights_and_the_head_shape(trained):
    m = json.loads((trained[3] / "manifest.json").read_text())["bc"]
    assert m["head_state"] == HEAD_STATE and m["program"] == HEAD_PROGRAM and "head" not in m
    assert (m["hidden_dim"], m["num_layers"], m["use_state"]) == (24, 3, True)


def test_rebuilt_head_acts_as_the_exported_program_and_the_model(trained):
    ds, data, model, path = trained
    policy = Policy.load(path)
    program = torch.export.load(str(path / HEAD_PROGRAM)).module()  # our own file: the old path
    want = predict_bc(model, data.images, data.states)
    for row in (0, 4, 13, 19):
        got = policy.act(_frame(ds, row), ds.states[row])
        f = torch.from_numpy(policy.embed(_frame(ds, row))).reshape(1, -1)
        s = torch.from_numpy(np.array(ds.states[row], np.float32)).reshape(1, -1)
        with torch.no_grad():
            old = program(f, s)[0].double().numpy()
        np.testing.assert_allclose(got, old, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got, want[row], rtol=1e-4, atol=1e-5)


def test_a_pickled_payload_as_head_program_runs_nothing(trained, copy, tmp_path):
    ds, _, _, path = trained
    marker = tmp_path / "marker"
    with open(copy / HEAD_PROGRAM, "wb") as f:
        pickle.dump(Payload(marker), f)
    _rehash(copy)  # a forger who re-hashes: the file is on the list, yet never loaded
    before = Policy.load(path).act(_frame(ds, 3), ds.states[3])
    after = Policy.load(copy).act(_frame(ds, 3), ds.states[3])
    np.testing.assert_array_equal(before, after)
    assert not marker.exists()


def test_an_old_manifest_pointing_head_at_the_program_still_loads_only_weights(trained, copy, tmp_path):
    ds, _, _, path = trained
    marker = tmp_path / "marker"
    torch.save({"x": Payload(marker)}, copy / HEAD_PROGRAM)

    def old_style(m):
        m["bc"]["head"] = HEAD_PROGRAM
        del m["bc"]["program"], m["bc"]["hidden_dim"], m["bc"]["num_layers"]  # from config

    _rehash(copy, old_style)
    got = Policy.load(copy).act(_frame(ds, 5), ds.states[5])
    np.testing.assert_array_equal(got, Policy.load(path).act(_frame(ds, 5), ds.states[5]))
    assert not marker.exists()


def test_a_pickled_payload_as_head_weights_is_refused_and_runs_nothing(copy, tmp_path):
    marker = tmp_path / "marker"
    state = torch.load(copy / HEAD_STATE, weights_only=True)
    state["head.0.weight"] = Payload(marker)
    torch.save(state, copy / HEAD_STATE)
    _rehash(copy)
    with pytest.raises(BundleError, match="BC head weights"):
        Policy.load(copy, backend="torch")  # the ONNX backend never reads the weights file
    assert not marker.exists()


def test_head_weights_of_the_wrong_shape_are_a_bundle_error(copy):
    _rehash(copy, lambda m: m["bc"].update(hidden_dim=7))
    with pytest.raises(BundleError, match="BC head weights.*re-export"):
        Policy.load(copy, backend="torch")


def test_a_head_path_outside_the_bundle_or_unhashed_is_refused(copy, tmp_path):
    shutil.copy(copy / HEAD_STATE, tmp_path / "outside.pt")
    _rehash(copy, lambda m: m["bc"].update(head_state="../outside.pt"))
    with pytest.raises(BundleError):
        Policy.load(copy)
    shutil.copy(copy / HEAD_STATE, copy / "bc" / "other.pt")
    _rehash(copy, lambda m: m["bc"].update(head_state="bc/other.pt"))  # not on the files list
    with pytest.raises(BundleError):
        Policy.load(copy)
