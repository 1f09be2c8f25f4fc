"""Loading never executes code; the manifest and every path it names are checked (issue 11)."""

from __future__ import annotations

import json
import logging
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from holodex_cli.artifacts import MANIFEST_SEAL, seal_manifest, sha256_file
from holodex_cli.cli import main
from holodex_cli.errors import EXIT_INPUT, EXIT_INTEGRITY, InputError
from holodex_cli.models.checkpoint import FORMAT, load_latest, save_checkpoint
from holodex_cli.runtime import Policy
from holodex_cli.runtime.base import ARCHITECTURES, build_architecture, fold_batchnorm
from holodex_cli.bundle.format import BundleError, BundleIntegrityError
from tests.knn.helpers import make_bundle
from tests.synthetic import make_dataset

MARKER = {"path": None}


def _plant(path: str) -> dict:
    """What the crafted pickles call when unpickled: writes a marker file."""
    Path(path).write_text("code from the file ran")
    return {}


class Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (_plant, (self.marker,))


def _evil_torch_file(path: Path, marker: Path, wrap=lambda p: {"weight": p}) -> None:
    torch.save(wrap(Payload(marker)), path)
    assert not marker.exists()


def test_the_payload_is_real(tmp_path):
    marker = tmp_path / "marker"
    pickle.loads(pickle.dumps(Payload(marker)))
    assert marker.exists()  # so a missing marker below means the loader refused to run it


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("loading")
    ds = make_dataset(root / "ds", episodes=2, frames=8)
    return ds, make_bundle(root, ds, options={"k": 5})


@pytest.fixture
def bundle(built, tmp_path):
    ds, path = built
    copy = tmp_path / "policy"
    shutil.copytree(path, copy)
    return ds, copy


def _edit_manifest(path: Path, change, reseal: bool = True, rehash: tuple[str, ...] = ()) -> None:
    m = json.loads((path / "manifest.json").read_text())
    change(m)
    for rel in rehash:
        m["files"][rel] = sha256_file(path / rel)
    (path / "manifest.json").write_text(json.dumps(m))
    if reseal:
        seal_manifest(path)


def frame(ds, i):
    return {"cam_1": np.array(ds.images("cam_1")[i])}


# -- checkpoints ------------------------------------------------------------------------------
def test_checkpoint_round_trip_keeps_numpy_state_exactly(tmp_path):
    rng = np.random.RandomState(3).get_state()
    payload = {"rng": {"numpy": rng, "torch": torch.get_rng_state()},
               "curve": [{"loss": np.float32(0.25), "step": np.int64(3)}], "t": (1, "a", None)}
    save_checkpoint(tmp_path, 7, payload)
    got = load_latest(tmp_path)
    assert got["format"] == FORMAT and got["step"] == 7 and got["t"] == (1, "a", None)
    assert got["rng"]["numpy"][0] == "MT19937" and np.array_equal(got["rng"]["numpy"][1], rng[1])
    assert got["rng"]["numpy"][1].dtype == rng[1].dtype and got["rng"]["numpy"][2:] == rng[2:]
    assert torch.equal(got["rng"]["torch"], payload["rng"]["torch"])
    loss = got["curve"][0]["loss"]
    assert type(loss) is np.float32 and loss == np.float32(0.25) and type(got["curve"][0]["step"]) is np.int64


def test_crafted_checkpoint_runs_nothing(tmp_path):
    marker = tmp_path / "marker"
    _evil_torch_file(tmp_path / "step_00000005.pt", marker,
                     lambda p: {"format": FORMAT, "step": 5, "method": p})
    with pytest.raises(InputError, match="could run code.*delete"):
        load_latest(tmp_path)
    assert not marker.exists()


def test_resume_from_a_crafted_checkpoint_exits_2_and_runs_nothing(tmp_path, capsys):
    ds = make_dataset(tmp_path / "ds", episodes=2, frames=6)
    ckpt = tmp_path / "enc.ckpt"
    ckpt.mkdir()
    marker = tmp_path / "marker"
    _evil_torch_file(ckpt / "step_00000002.pt", marker, lambda p: {"format": FORMAT, "step": 2, "x": p})
    with pytest.raises(SystemExit) as e:
        main(["-q", "train-encoder", str(ds.path), "--out", str(tmp_path / "enc"), "--backbone",
              "small", "--image-size", "32", "--steps", "4", "--batch-size", "4", "--resume",
              "--val-episodes", "none"])
    err = capsys.readouterr().err
    assert e.value.code == EXIT_INPUT and "could run code" in err and "Traceback" not in err
    assert not marker.exists()


# -- bundles ----------------------------------------------------------------------------------
def test_runtime_architectures_match_the_training_backbones():
    from holodex_cli.models.backbones import build_backbone

    x = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    for arch in ARCHITECTURES:
        torch.manual_seed(1)
        ref = build_backbone(arch).eval()
        for m in ref.modules():  # non-trivial BatchNorm statistics
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
        net = build_architecture(arch).eval()
        net.load_state_dict(ref.state_dict(), strict=True)
        with torch.no_grad():
            torch.testing.assert_close(net(x), ref(x), rtol=0, atol=1e-6)
            folded = fold_batchnorm(net)
            assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
            want = ref(x)  # folding changes float rounding only
            assert float((folded(x) - want).abs().max()) <= 1e-5 * float(want.abs().max())
        assert net.feature_dim == ref.feature_dim
    with pytest.raises(BundleError, match="architecture 'vit' is not supported"):
        build_architecture("vit")


def test_crafted_weights_file_runs_nothing(bundle, tmp_path):
    _, path = bundle
    marker = tmp_path / "marker"
    _evil_torch_file(path / "encoder" / "backbone.pt", marker)
    _edit_manifest(path, lambda m: None, rehash=("encoder/backbone.pt",))  # re-hashed: passes the check
    with pytest.raises(BundleError, match="cannot load the encoder weights .*only the small backbone's tensors"):
        Policy.load(path, backend="torch")  # the ONNX backend never reads the weights file
    assert not marker.exists()


def test_crafted_exported_program_is_never_loaded(bundle, tmp_path):
    ds, path = bundle
    marker = tmp_path / "marker"
    _evil_torch_file(path / "encoder" / "encoder.pt2", marker)
    _edit_manifest(path, lambda m: None, rehash=("encoder/encoder.pt2",))
    p = Policy.load(path)
    assert np.isfinite(p.act(frame(ds, 3), ds.states[3])).all()
    assert not marker.exists()
    with pytest.raises(ValueError, match="no longer supported: torch.export.load unpickles"):
        Policy.load(path, encoder="exported")
    assert not marker.exists()


def test_files_outside_the_hash_list_or_the_bundle_are_refused(bundle, tmp_path):
    _, path = bundle
    marker = tmp_path / "marker"
    _evil_torch_file(path / "encoder" / "evil.pt", marker)
    _edit_manifest(path, lambda m: m["encoder"].update(state_dict="encoder/evil.pt"))
    with pytest.raises(BundleError, match="names the file encoder/evil.pt, which is not among its hashed files"):
        Policy.load(path)
    _edit_manifest(path, lambda m: m["encoder"].update(state_dict="encoder/backbone.pt"))
    outside = tmp_path / "outside.npy"
    np.save(outside, np.zeros(3))
    for rel in ("../outside.npy", str(outside), "tables/../../outside.npy", "", "./tables/state.npy"):
        _edit_manifest(path, lambda m: m["vinn"]["tables"].update(state=rel))
        with pytest.raises(BundleError, match="not a plain relative path inside the bundle"):
            Policy.load(path)
    _edit_manifest(path, lambda m: m["files"].update({"../outside.npy": sha256_file(outside)}))
    with pytest.raises(BundleError, match="'../outside.npy', which is not a plain relative path"):
        Policy.load(path)
    assert not marker.exists()


def test_a_link_out_of_the_bundle_is_refused(bundle, tmp_path):
    _, path = bundle
    outside = tmp_path / "state.npy"
    shutil.move(path / "tables" / "state.npy", outside)
    (path / "tables" / "state.npy").symlink_to(outside)  # same bytes: the sha256 check passes
    with pytest.raises(BundleError, match="tables/state.npy resolves outside the bundle"):
        Policy.load(path)


def test_manifest_edits_fail_the_integrity_check(bundle, capsys):
    ds, path = bundle
    assert Policy.load(path).options()["k"] == 5
    _edit_manifest(path, lambda m: m["policy"]["options"].update(k=7), reseal=False)
    with pytest.raises(BundleIntegrityError, match="manifest.json failed its check against manifest.sha256"):
        Policy.load(path)
    with pytest.raises(SystemExit) as e:
        main(["-q", "act", str(path), str(ds.path)])
    assert e.value.code == EXIT_INTEGRITY and "manifest.sha256" in capsys.readouterr().err
    (path / MANIFEST_SEAL).unlink()
    with pytest.raises(BundleIntegrityError, match="has no manifest.sha256"):
        Policy.load(path)


def test_format_1_bundles_still_load_with_a_warning(bundle, caplog):
    _, path = bundle
    _edit_manifest(path, lambda m: m.update(format_version=1), reseal=False)
    (path / MANIFEST_SEAL).unlink()
    with caplog.at_level(logging.WARNING):
        assert Policy.load(path).options()["k"] == 5
    assert "format 1 bundle" in caplog.text


def test_damaged_faiss_file_or_inconsistent_manifest_after_rehashing(bundle, capsys):
    ds, path = bundle
    keep = (path / "index" / "index.faiss").read_bytes()
    (path / "index" / "index.faiss").write_bytes(b"not a faiss index")
    _edit_manifest(path, lambda m: None, rehash=("index/index.faiss",))
    with pytest.raises(BundleError, match="inconsistent bundle .*re-export"):
        Policy.load(path)
    with pytest.raises(SystemExit) as e:
        main(["-q", "act", str(path), str(ds.path)])
    err = capsys.readouterr().err
    assert e.value.code == EXIT_INPUT and "re-export" in err and "Traceback" not in err
    (path / "index" / "index.faiss").write_bytes(keep)
    _edit_manifest(path, lambda m: m["encoder"].pop("mean"), rehash=("index/index.faiss",))
    with pytest.raises(BundleError, match="inconsistent bundle \\(KeyError: 'mean'\\)"):
        Policy.load(path)


def test_dataset_array_paths_stay_inside_the_dataset(tmp_path):
    from holodex_cli.io.dataset import Dataset

    ds = make_dataset(tmp_path / "ds", episodes=1, frames=4)
    m = json.loads((ds.path / "manifest.json").read_text())
    name = next(iter(m["arrays"]))
    m["arrays"][name]["file"] = "../elsewhere.bin"
    (ds.path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match="'../elsewhere.bin', which is not a plain relative path inside the dataset"):
        Dataset.open(ds.path)
