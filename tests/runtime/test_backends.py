"""ONNX and torch backends give the same policy: every architecture, BC heads, preprocessing,
old bundles, and the ONNX file under the hash check."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from holodex_cli import imageops
from holodex_cli.artifacts import seal_manifest, sha256_file
from holodex_cli.bundle.vinn import write_vinn_bundle
from holodex_cli.vinn_core.faiss_index import make_faiss_index
from holodex_cli.vinn_core.retrieval import VinnOptions, next_rows
from holodex_cli.models.backbones import build_backbone
from holodex_cli.models.encoder_store import EncoderSpec
from holodex_cli.runtime import BundleError, BundleIntegrityError, Policy
from holodex_cli.runtime import preprocess
from holodex_cli.runtime.architectures import ARCHITECTURES

RAW, CROP, STORED, SIZE, N, D = (40, 48), (4, 2, 40, 36), (30, 30), 32, 12, 5


def _bundle(root, arch: str, seed: int = 0, input_stage: str = "rgb"):
    """A VINN bundle whose index holds torch's embeddings of ``N`` random raw frames."""
    torch.manual_seed(seed)
    backbone = build_backbone(arch, input_stage).eval()
    spec = EncoderSpec(arch=arch, image_size=SIZE, feature_dim=backbone.feature_dim,
                       cameras=["cam_1"], mean=[0.5, 0.45, 0.4], std=[0.25, 0.25, 0.25],
                       input_stage=input_stage)
    rng = np.random.default_rng(seed)
    raw = rng.integers(0, 256, (N, *RAW, 3), dtype=np.uint8)
    stored = imageops.crop_resize(raw, CROP, STORED)
    x = imageops.to_model_input(torch.from_numpy(stored), SIZE, spec.mean, spec.std)
    with torch.no_grad():
        emb = backbone(x).numpy()
    episode = np.repeat(np.arange(2, dtype=np.int32), N // 2)
    tables = {"state": rng.standard_normal((N, D)).astype(np.float32), "next_row": next_rows(episode, 1),
              "episode": episode, "frame": np.tile(np.arange(N // 2), 2).astype(np.int64),
              "dataset_row": np.arange(N, dtype=np.int64), "timestamp": np.arange(N, dtype=np.int64)}
    pre = {"cam_1": {"source_height": RAW[0], "source_width": RAW[1], "crop": list(CROP),
                     "height": STORED[0], "width": STORED[1]}}
    path = root / f"policy_{arch}_{input_stage}"
    write_vinn_bundle(path, backbone=backbone, spec=spec, cameras=["cam_1"], camera_preprocess=pre,
                      faiss_index=make_faiss_index(emb, "flat"), tables=tables,
                      options=VinnOptions(k=1, buffer=0, k_ahead=1), joint_names=[f"j{i}" for i in range(D)],
                      rate_hz=5.0, check_inputs=x)
    return path, raw, stored, tables


@pytest.mark.parametrize("arch", list(ARCHITECTURES))
def test_onnx_and_torch_backends_agree_for_every_architecture(tmp_path, arch):
    path, raw, stored, tables = _bundle(tmp_path, arch)
    onnx, eager = Policy.load(path, backend="onnx"), Policy.load(path, backend="torch")
    assert (onnx.runtime.backend, eager.runtime.backend) == ("onnx", "torch")
    for i in range(0, N, 3):
        for image in (raw[i], stored[i]):  # raw camera size (crop + resize) and stored size
            a, b = onnx.embed({"cam_1": image}), eager.embed({"cam_1": image})
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * float(np.abs(b).max()))
            state = tables["state"][i].astype(np.float64) + 0.1
            np.testing.assert_array_equal(onnx.act({"cam_1": image}, state),
                                          eager.act({"cam_1": image}, state))
            (a_why,), (b_why,) = onnx.explain(), eager.explain()
            assert a_why["row"] == b_why["row"] == i and a_why["weight"] == b_why["weight"]
            assert a_why["distance"] == pytest.approx(b_why["distance"], abs=1e-3)


@pytest.mark.parametrize("stage", ["standardize", "gray"])
def test_both_backends_run_the_encoders_input_stage(tmp_path, stage):
    path, raw, stored, tables = _bundle(tmp_path, "small-spatial", input_stage=stage)
    assert json.loads((path / "manifest.json").read_text())["encoder"]["input_stage"] == stage
    onnx, eager = Policy.load(path, backend="onnx"), Policy.load(path, backend="torch")
    for i in range(0, N, 3):  # rows with a next row (an episode's last frame is never retrieved)
        # a frame under a dimmer light and lower contrast is, for the stage, the same frame
        dim = (stored[i].astype(np.float32) * 0.6 + 20).round().astype(np.uint8)
        for policy in (onnx, eager):
            policy.act({"cam_1": stored[i]}, tables["state"][i].astype(np.float64))
            assert policy.explain()[0]["row"] == i  # the index was embedded through the stage
            policy.act({"cam_1": dim}, tables["state"][i].astype(np.float64))
            assert policy.explain()[0]["row"] == i
        np.testing.assert_allclose(onnx.embed({"cam_1": raw[i]}), eager.embed({"cam_1": raw[i]}),
                                   rtol=1e-4, atol=1e-4)


def test_an_input_stage_the_runtime_does_not_know_is_refused(tmp_path):
    path = _bundle(tmp_path, "small", input_stage="gray")[0]
    _reseal(path, lambda m: m["encoder"].update(input_stage="sepia"))
    with pytest.raises(BundleError, match="input stage 'sepia' is not supported"):
        Policy.load(path, backend="torch")


def test_auto_picks_onnx_when_it_is_installed(tmp_path):
    path = _bundle(tmp_path, "small")[0]
    assert Policy.load(path).runtime.backend == "onnx"
    with pytest.raises(ValueError, match="backend must be one of auto, onnx, torch, got 'tensorrt'"):
        Policy.load(path, backend="tensorrt")


@pytest.mark.parametrize("geometry", [((240, 320), (40, 0, 240, 240), (128, 128)),
                                      ((48, 64), (8, 4, 40, 40), (24, 24)),
                                      ((480, 640), None, (96, 128)), ((32, 32), None, (64, 48)),
                                      ((100, 77), (3, 5, 60, 70), (33, 17))])
def test_numpy_crop_resize_equals_ingests_bit_for_bit(geometry):
    (h, w), crop, size = geometry
    rng = np.random.default_rng(h)
    noise = rng.integers(0, 256, (2, h, w, 3), dtype=np.uint8)
    smooth = (np.cumsum(rng.integers(0, 3, (2, h, w, 3)), axis=2) % 256).astype(np.uint8)
    for img in (noise, smooth):
        np.testing.assert_array_equal(preprocess.crop_resize(img, crop, size),
                                      imageops.crop_resize(img, crop, size))


def test_numpy_model_input_equals_torchs():
    rng = np.random.default_rng(0)
    mean, std = [0.485, 0.456, 0.406], [0.229, 0.224, 0.225]
    same = rng.integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    np.testing.assert_array_equal(preprocess.to_model_input(same, 64, mean, std),
                                  imageops.to_model_input(torch.from_numpy(same), 64, mean, std).numpy())
    for shape, size in (((100, 90), 128), ((100, 90), 64), ((30, 30), 32)):
        x = rng.integers(0, 256, (2, *shape, 3), dtype=np.uint8)
        np.testing.assert_allclose(preprocess.to_model_input(x, size, mean, std),
                                   imageops.to_model_input(torch.from_numpy(x), size, mean, std).numpy(),
                                   atol=1e-4)


def test_a_recorded_raw_frame_becomes_the_datasets_stored_frame(tmp_path):
    path, raw, stored, _ = _bundle(tmp_path, "small")
    p = Policy.load(path, backend="onnx")
    for i in range(N):
        got = p.frames({"cam_1": raw[i]})[0]
        assert np.abs(got.astype(int) - stored[i].astype(int)).max() <= 1  # in fact 0
        np.testing.assert_array_equal(got, stored[i])


def _reseal(path, edit):
    m = json.loads((path / "manifest.json").read_text())
    edit(m)
    for rel in list(m["files"]):
        if (path / rel).is_file():
            m["files"][rel] = sha256_file(path / rel)
    (path / "manifest.json").write_text(json.dumps(m, indent=2))
    seal_manifest(path)


def test_a_tampered_onnx_file_is_refused(tmp_path):
    path = _bundle(tmp_path, "small")[0]
    with open(path / "encoder" / "encoder.onnx", "r+b") as f:
        f.seek(-5, 2)
        f.write(b"\x00\x01\x02")
    for backend in ("onnx", "auto", "torch"):
        with pytest.raises(BundleIntegrityError, match="encoder/encoder.onnx failed its sha256 check"):
            Policy.load(path, backend=backend)
    (path / "encoder" / "encoder.onnx").write_bytes(b"not a graph")
    _reseal(path, lambda m: None)  # re-hashed: passes the check, but is no ONNX graph
    with pytest.raises(BundleError, match="cannot load the ONNX graph"):
        Policy.load(path, backend="onnx")


def test_an_onnx_path_outside_the_bundle_is_refused(tmp_path):
    path = _bundle(tmp_path, "small")[0]
    shutil.copy(path / "encoder" / "encoder.onnx", tmp_path / "outside.onnx")
    _reseal(path, lambda m: m["encoder"].update(onnx="../outside.onnx"))
    with pytest.raises(BundleError, match="not a plain relative path inside the bundle"):
        Policy.load(path, backend="onnx")


def test_a_bundle_without_onnx_loads_with_torch(tmp_path):
    path, raw, _, _ = _bundle(tmp_path, "small")
    want = Policy.load(path, backend="torch").embed({"cam_1": raw[0]})
    (path / "encoder" / "encoder.onnx").unlink()

    def old(m):
        del m["files"]["encoder/encoder.onnx"], m["encoder"]["onnx"]
        m["format_version"] = 2
    _reseal(path, old)
    p = Policy.load(path)
    assert p.runtime.backend == "torch"
    np.testing.assert_array_equal(p.embed({"cam_1": raw[0]}), want)
    with pytest.raises(BundleError, match="has no ONNX encoder .* backend='torch'"):
        Policy.load(path, backend="onnx")


@pytest.fixture(scope="module")
def bc_bundles(tmp_path_factory):
    from holodex_cli.models.bc import BCConfig, bc_data, train_bc
    from tests.bc_bundles import export_bc
    from tests.synthetic import make_dataset

    tmp = tmp_path_factory.mktemp("bc_backends")
    ds = make_dataset(tmp / "ds", episodes=2, frames=6, size=32, state_dim=4)
    data = bc_data(ds, ds.rows(), ["cam_1"])
    out = {}
    for use_state in (True, False):
        model = train_bc(data, BCConfig(arch="small", image_size=32, steps=2, batch_size=4,
                                        use_state=use_state))
        out[use_state] = export_bc(model, ds, tmp / f"policy_{use_state}")["path"]
    return ds, out


@pytest.mark.parametrize("use_state", [True, False])
def test_bc_heads_agree_across_backends(bc_bundles, use_state):
    ds, paths = bc_bundles
    onnx, eager = Policy.load(paths[use_state], backend="onnx"), Policy.load(paths[use_state], backend="torch")
    assert onnx.runtime.backend == "onnx"
    for row in (0, 5, 11):
        image = {"cam_1": np.asarray(ds.images("cam_1")[row])}
        np.testing.assert_allclose(onnx.act(image, ds.states[row]), eager.act(image, ds.states[row]),
                                   rtol=1e-4, atol=1e-5)
    m = json.loads((Path(paths[use_state]) / "manifest.json").read_text())
    assert m["bc"]["onnx"] == "bc/head.onnx" and "bc/head.onnx" in m["files"]


def test_an_onnx_graph_reaching_for_files_outside_it_is_refused(tmp_path, monkeypatch):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper
    from onnx.external_data_helper import set_external_data

    path = _bundle(tmp_path, "small")[0]
    secret = tmp_path / "secret.bin"
    secret.write_bytes(np.full(4, 7, np.float32).tobytes())
    monkeypatch.chdir(tmp_path)
    for location in ("secret.bin", str(secret), "../../secret.bin"):
        w = numpy_helper.from_array(np.ones((1, 4), np.float32), "w")
        graph = helper.make_graph([helper.make_node("Add", ["images", "w"], ["features"])], "g",
                                  [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 4])],
                                  [helper.make_tensor_value_info("features", TensorProto.FLOAT, [1, 4])], [w])
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
        set_external_data(model.graph.initializer[0], location=location)
        model.graph.initializer[0].data_location = TensorProto.EXTERNAL
        model.graph.initializer[0].ClearField("raw_data")
        onnx.save(model, str(path / "encoder" / "encoder.onnx"), save_as_external_data=False)
        _reseal(path, lambda m: None)
        with pytest.raises(BundleError, match="cannot load the ONNX graph"):
            Policy.load(path, backend="onnx")


def test_a_pool_onnx_cannot_express_is_binned_and_agrees(tmp_path):
    from holodex_cli.bundle.onnx_export import export_encoder_onnx

    torch.manual_seed(0)
    net = build_backbone("small-spatial").eval()  # 100 px -> 7x7 features pooled to 2x2
    x = torch.randn(3, 3, 100, 100)
    info = export_encoder_onnx(net, 100, tmp_path / "enc.onnx", x)
    import onnxruntime as ort

    got = ort.InferenceSession(str(tmp_path / "enc.onnx")).run(None, {"images": x[:1].numpy()})[0]
    with torch.no_grad():
        np.testing.assert_allclose(got, net(x[:1]).numpy(), rtol=1e-4, atol=1e-5)
    assert info["onnx_max_abs_error"] <= 1e-4


def test_a_model_onnx_cannot_express_gives_a_bundle_that_loads_with_torch(tmp_path, monkeypatch, caplog):
    import logging

    import holodex_cli.bundle.onnx_export as onnx_export

    caplog.set_level(logging.WARNING)  # an earlier in-process `holodex -q` leaves the root at ERROR

    def refuse(*args, **kwargs):
        raise RuntimeError("Unsupported: ONNX export of operator frobnicate")
    monkeypatch.setattr(onnx_export.torch.onnx, "export", refuse)
    path, raw, _, _ = _bundle(tmp_path, "small")
    m = json.loads((path / "manifest.json").read_text())
    assert "onnx" not in m["encoder"] and "frobnicate" in m["encoder"]["onnx_error"]
    assert "encoder/encoder.onnx" not in m["files"] and "loads with the torch backend" in caplog.text
    assert Policy.load(path).runtime.backend == "torch"
    assert np.isfinite(Policy.load(path).embed({"cam_1": raw[0]})).all()
