"""export --quantize int8: an int8 encoder kept only when retrieval on the index's own frames is
unchanged, used only when loaded with precision="int8"; format 3 bundles still load."""

import json

import numpy as np
import pytest

from holodex_cli.artefact_kinds import POLICY
from holodex_cli.artifacts import hash_tree, seal_manifest, sha256_file
from holodex_cli.bundle import vinn as vinn_bundle
from holodex_cli.errors import UsageError
from holodex_cli.knn.export import export_policy
from holodex_cli.runtime import BundleError, Policy
from tests.knn.helpers import make_bundle
from tests.synthetic import make_dataset


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("int8")
    ds = make_dataset(root / "ds", episodes=3, frames=10, skip=3)
    path = make_bundle(root, ds, options={"k": 1, "buffer": 0})
    summary = export_policy(root / "policy_index", root / "int8", {"k": 1, "buffer": 0}, quantize="int8")
    return root, ds, path, root / "int8", summary


def test_int8_bundle_carries_a_checked_int8_encoder(built):
    root, ds, plain, path, summary = built
    m = json.loads((path / "manifest.json").read_text())
    assert m["format_version"] == POLICY.format_version and m["config"]["quantize"] == "int8"
    assert "encoder/encoder.int8.onnx" in m["files"] and m["files"] == hash_tree(path)
    enc = m["encoder"]
    assert enc["onnx_int8"] == "encoder/encoder.int8.onnx" and enc["onnx"] == "encoder/encoder.onnx"
    assert enc["int8_checked_on"] == 30 and enc["int8_nearest_agreement"] >= 0.99
    assert enc["int8_max_rel_error"] <= enc["int8_rel_error_bound"] == vinn_bundle.INT8_MAX_REL_ERROR
    assert summary["int8_check"]["int8_nearest_agreement"] == enc["int8_nearest_agreement"]
    assert "encoder/encoder.int8.onnx" not in json.loads((plain / "manifest.json").read_text())["files"]


def test_float_stays_the_default_and_int8_finds_the_same_frames(built):
    root, ds, plain, path, _ = built
    # the plain nearest-frame rule: min_step's filter depends on the state as well as the image
    default = Policy.load(path, min_step=0.0)
    assert default.runtime.precision == "float32" and default._encoder.graph == "encoder/encoder.onnx"
    int8 = Policy.load(path, precision="int8", min_step=0.0)
    assert int8.runtime.backend == "onnx" and int8._encoder.graph == "encoder/encoder.int8.onnx"
    same = 0
    for r in range(ds.num_frames):
        image = {"cam_1": np.array(ds.images("cam_1")[r])}
        a, b = default.act(image, ds.states[r]), int8.act(image, ds.states[r])
        same += default.explain()[0]["row"] == int8.explain()[0]["row"]
        if default.explain()[0]["row"] == int8.explain()[0]["row"]:
            np.testing.assert_array_equal(a, b)  # same neighbour, same action
        e, q = default.embed(image), int8.embed(image)
        assert np.linalg.norm(q - e) <= vinn_bundle.INT8_MAX_REL_ERROR * np.linalg.norm(e)
    assert same / ds.num_frames >= 0.99


def test_int8_refused_where_it_cannot_be_had(built):
    root, ds, plain, path, _ = built
    with pytest.raises(BundleError, match="has no int8 encoder; export it with `quantize` int8"):
        Policy.load(plain, precision="int8")
    with pytest.raises(ValueError, match="precision='int8' runs the bundle's int8 ONNX encoder: use backend='onnx'"):
        Policy.load(path, precision="int8", backend="torch")
    with pytest.raises(ValueError, match="precision must be one of float32, int8, got 'fp16'"):
        Policy.load(path, precision="fp16")
    with pytest.raises(UsageError, match="unknown quantization 'fp4'"):
        export_policy(root / "policy_index", root / "never", {}, quantize="fp4")
    assert not (root / "never").exists()


def test_an_int8_encoder_that_changes_retrieval_is_not_exported(built, monkeypatch):
    root = built[0]
    monkeypatch.setattr(vinn_bundle, "INT8_MIN_AGREEMENT", 1.01)  # no encoder can pass
    with pytest.raises(UsageError, match=r"`quantize` int8: the int8 encoder changes retrieval on the "
                                         r"index's own frames: the same nearest row for .* of 30"):
        export_policy(root / "policy_index", root / "refused", {}, quantize="int8")
    assert not (root / "refused").exists()


def test_a_format_3_bundle_still_loads(built, tmp_path):
    import shutil

    plain = built[2]
    old = tmp_path / "v3"
    shutil.copytree(plain, old)
    m = json.loads((old / "manifest.json").read_text())
    m["format_version"] = 3
    (old / "manifest.json").write_text(json.dumps(m, indent=2))
    seal_manifest(old)
    assert sha256_file(old / "encoder" / "encoder.onnx") == m["files"]["encoder/encoder.onnx"]
    for backend in ("onnx", "torch"):
        p = Policy.load(old, backend=backend)
        assert p.runtime.precision == "float32"
    with pytest.raises(BundleError, match="has no int8 encoder"):
        Policy.load(old, precision="int8")


def test_an_int8_policy_in_a_fresh_process_imports_no_torch(built):
    import subprocess
    import sys
    from pathlib import Path

    path = built[3]
    script = ("import sys, json, numpy as np\n"
              "from holodex_cli.runtime import Policy\n"
              "p = Policy.load(sys.argv[1], precision='int8')\n"
              "a = p.act({'cam_1': np.zeros((32, 32, 3), np.uint8)}, np.zeros(16))\n"
              "print(json.dumps({'backend': p.runtime.backend, 'finite': bool(np.isfinite(a).all()),\n"
              "                  'mods': sorted(m for m in sys.modules if m.split('.')[0] in\n"
              "                                 ('torch', 'onnx', 'typer', 'rich', 'holodex_cli'))}))\n")
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[2], timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["backend"] == "onnx" and info["finite"]
    assert not [m for m in info["mods"] if m.split(".")[0] in ("torch", "onnx", "typer", "rich")]
    assert "holodex_cli.bundle.vinn" not in info["mods"] and "holodex_cli.bundle.onnx_export" not in info["mods"]


def test_act_replays_an_int8_policy_with_the_int8_check(built):
    from holodex_cli.knn.replay import replay

    root, ds, plain, path, _ = built
    res = replay(path, ds.path, overrides={"precision": "int8"})
    chk = res.self_check
    assert chk["precision"] == "int8" and chk["tolerance"] == vinn_bundle.INT8_MAX_REL_ERROR
    assert chk["passed"] and chk["frames_checked"] == 30 and chk["misses"] == 0
    assert chk["self_hits"] + chk["duplicate_ties"] == 30 and chk["max_self_distance"] > 1e-4
    exact = replay(path, ds.path).self_check  # float: the exact check, as before
    assert exact["precision"] == "float32" and exact["passed"] and exact["max_self_distance"] < 1e-5
