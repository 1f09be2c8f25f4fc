"""The thin runtime: load, act, explain, reset; overrides; every bad input; hash check."""

import shutil

import numpy as np
import pytest

from holodex_cli.errors import IntegrityError
from holodex_cli.policy import PolicyLike
from holodex_cli.runtime import BundleError, BundleIntegrityError, Policy
from tests.knn.helpers import make_bundle
from tests.synthetic import make_dataset


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("runtime")
    ds = make_dataset(root / "ds", episodes=3, frames=10, skip=2)
    path = make_bundle(root, ds, options={"k": 3})
    return ds, path


def frame(ds, row):
    return {"cam_1": np.array(ds.images("cam_1")[row])}


def test_policy_like_attributes(built):
    ds, path = built
    p = Policy.load(path)
    assert isinstance(p, PolicyLike)
    assert p.cameras == ["cam_1"] and p.camera_shapes == {"cam_1": (32, 32)}
    assert p.joint_names == ds.joint_names and p.rate_hz == 5.0
    assert p.options()["k"] == 3 and p.options()["k_ahead"] == 2


def test_nearest_self_retrieval_gives_exactly_the_demo_step(built):
    ds, path = built
    p = Policy.load(path, k=1, weighting="nearest", min_step=0.0)  # the plain rule: s[t+k] - s[t]
    nxt = ds.next_indices()
    for row in (0, 9, 14, 29):
        a = p.act(frame(ds, row), ds.states[row])
        why = p.explain()
        assert why[0]["row"] == row or why[0]["image_distance"] <= 1e-5  # itself or a duplicate image
        if why[0]["row"] == row:
            assert why[0]["distance"] < 1e-5 and why[0]["weight"] == 1.0
            assert (why[0]["episode"], why[0]["frame"]) == (row // 10, row % 10)
            np.testing.assert_array_equal(a, ds.states[nxt[row]].astype(np.float64)
                                          - ds.states[row].astype(np.float64))


def test_explain_weights_and_modes(built):
    ds, path = built
    # images only (no state term): the relative mode below must not depend on the state
    p = Policy.load(path, weighting="uniform", state_weight=0.0)
    a = p.act(frame(ds, 4), ds.states[4])
    why = p.explain()
    assert [d["rank"] for d in why] == [0, 1, 2] and sum(d["weight"] for d in why) == pytest.approx(1.0)
    assert all(why[i]["distance"] <= why[i + 1]["distance"] for i in range(2))
    future = np.mean([ds.states[d["dataset_row"] - d["frame"] + min(d["frame"] + 2, 9)] for d in why], axis=0)
    np.testing.assert_allclose(a, future - ds.states[4], rtol=1e-6, atol=1e-6)
    rel = Policy.load(path, weighting="uniform", mode="relative", state_weight=0.0)
    r = rel.act(frame(ds, 4), ds.states[4] + 100.0)  # relative mode ignores the current state
    past = np.mean([ds.states[d["dataset_row"]] for d in why], axis=0)
    np.testing.assert_allclose(r, future - past, rtol=1e-6, atol=1e-6)


def test_k_ahead_override_recomputes_the_next_table(built):
    ds, path = built
    p = Policy.load(path, k=1, weighting="nearest", k_ahead=4)
    a = p.act(frame(ds, 7), ds.states[7])
    row = p.explain()[0]["row"]
    assert p.explain()[0]["next_row"] == min(row + 4, (row // 10) * 10 + 9)
    np.testing.assert_allclose(a, ds.states[p.explain()[0]["next_row"]] - ds.states[7].astype(np.float64))


def test_buffer_and_reset(built):
    ds, path = built
    p = Policy.load(path, k=1, weighting="nearest", buffer=3)
    picks = []
    for _ in range(4):
        p.act(frame(ds, 12), ds.states[12])
        picks.append(p.explain()[0]["row"])
    assert len(set(picks[:4])) == 4  # never re-picks one of the last 3
    p.reset()
    assert p.explain() == []
    p.act(frame(ds, 12), ds.states[12])
    assert p.explain()[0]["row"] == picks[0]


def test_bgr_is_converted(built):
    ds, path = built
    p = Policy.load(path)
    rgb = frame(ds, 3)
    want = p.embed(rgb)
    got = p.embed({"cam_1": np.ascontiguousarray(rgb["cam_1"][..., ::-1])}, channel_order="BGR")
    np.testing.assert_array_equal(got, want)
    assert not np.allclose(p.embed({"cam_1": np.ascontiguousarray(rgb["cam_1"][..., ::-1])}), want)


def test_raw_camera_images_are_cropped_and_resized_like_ingest(tmp_path):
    from holodex_cli.artifacts import atomic_directory
    from holodex_cli.imageops import crop_resize
    from holodex_cli.io.dataset import CameraSpec, DatasetWriter, Dataset

    rng = np.random.default_rng(1)
    raw = rng.integers(0, 256, (6, 48, 64, 3), dtype=np.uint8)
    crop = (8, 4, 40, 40)
    stored = crop_resize(raw, crop, (24, 24))
    spec = CameraSpec("cam_1", "/c", 24, 24, source_height=48, source_width=64, crop=crop)
    with atomic_directory(tmp_path / "ds") as tmp:
        w = DatasetWriter(tmp, [spec], ["a", "b"], skip=1, hz=10.0)
        w.begin_episode("e")
        w.append(images={"cam_1": stored}, states=rng.standard_normal((6, 2)),
                 timestamps=np.arange(6), tick_index=np.arange(6))
        w.end_episode()
        w.close()
    ds = Dataset.open(tmp_path / "ds")
    path = make_bundle(tmp_path, ds)
    p = Policy.load(path)
    assert p.camera_shapes == {"cam_1": (48, 64)} and p.stored_shapes == {"cam_1": (24, 24)}
    np.testing.assert_array_equal(p.embed({"cam_1": raw[2]}), p.embed({"cam_1": stored[2]}))
    with pytest.raises(ValueError, match=r"image shape \(40, 40, 3\) is neither the raw camera size "
                                         r"\(48, 64, 3\) nor the dataset's stored size \(24, 24, 3\)"):
        p.act({"cam_1": raw[2][:40, :40]}, np.zeros(2))


@pytest.mark.parametrize("images, state, kwargs, message", [
    ({"cam_9": None}, None, {}, r"unknown camera\(s\) 'cam_9'; this policy takes cam_1"),
    ({}, None, {}, "missing image for camera 'cam_1'"),
    ([np.zeros((32, 32, 3), np.uint8)], None, {}, "images must be a dict of camera name"),
    ({"cam_1": [[0]]}, None, {}, "camera 'cam_1': image must be a numpy array, got list"),
    ({"cam_1": np.zeros((32, 32, 3), np.float32)}, None, {}, "image dtype float32, expected uint8"),
    ({"cam_1": np.zeros((32, 32), np.uint8)}, None, {}, r"image shape \(32, 32\) is neither"),
    ({"cam_1": np.zeros((32, 32, 4), np.uint8)}, None, {}, r"image shape \(32, 32, 4\) is neither"),
    (None, None, {"channel_order": "RGBA"}, "channel_order must be 'RGB' or 'BGR', got 'RGBA'"),
    (None, None, {"channel_order": "rgb"}, "channel_order must be 'RGB' or 'BGR'"),
    (None, np.zeros(15), {}, r"state must have shape \(16,\) in the order joint_0.0 .. joint_15.0, got shape \(15,\)"),
    (None, np.zeros((1, 16)), {}, r"state must have shape \(16,\)"),
    (None, np.r_[np.zeros(3), np.nan, np.zeros(12)], {}, r"state contains NaN or inf at index \[3\] \(joint_3.0\)"),
    (None, np.r_[np.inf, np.zeros(15)], {}, r"NaN or inf at index \[0\]"),
    (None, "sixteen", {}, "state must be 16 numbers"),
])
def test_bad_inputs(built, images, state, kwargs, message):
    ds, path = built
    p = Policy.load(path)
    images = frame(ds, 0) if images is None else images
    state = ds.states[0] if state is None else state
    with pytest.raises(ValueError, match=message):
        p.act(images, state, **kwargs)


def test_bad_load_options(built):
    _, path = built
    with pytest.raises(ValueError, match=r"unknown option\(s\) colour; vinn policies take k, "):
        Policy.load(path, colour="red")
    with pytest.raises(ValueError, match="unknown `weighting` 'max'"):
        Policy.load(path, weighting="max")
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        Policy.load(path, threads=0)


def test_altered_or_incomplete_bundle_fails_its_hash_check(built, tmp_path):
    _, path = built
    copy = tmp_path / "policy"
    shutil.copytree(path, copy)
    with open(copy / "tables" / "state.npy", "r+b") as f:
        f.seek(-1, 2)
        f.write(b"\x7f")
    with pytest.raises(BundleIntegrityError, match="tables/state.npy failed its sha256 check"):
        Policy.load(copy)
    assert issubclass(BundleIntegrityError, IntegrityError) and issubclass(BundleIntegrityError, ValueError)
    Policy.load(copy, verify=False)  # the caller may skip the check, at their own risk
    (copy / "encoder" / "encoder.pt2").unlink()
    with pytest.raises(BundleIntegrityError, match="bundle file encoder/encoder.pt2 is missing"):
        Policy.load(copy)
    with pytest.raises(BundleError, match="no such policy"):
        Policy.load(tmp_path / "nothing")
    with pytest.raises(BundleError, match="expected a policy"):
        Policy.load(path.parent / "policy_index")


def test_state_dict_encoder_matches_the_exported_program(built):
    ds, path = built
    a = Policy.load(path).embed(frame(ds, 5))
    b = Policy.load(path, encoder="state_dict", channels_last=False).embed(frame(ds, 5))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_search_knobs_of_approximate_indices(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=8, frames=10)
    path = make_bundle(tmp_path, ds, index_type="ivf", ivf_nlist=2)
    p = Policy.load(path, nprobe=1)
    assert p.index.nprobe == 1 and p.bundle.manifest["vinn"]["index_params"]["nlist"] == 2
    assert Policy.load(path).index.nprobe == 2  # as built (auto: 32, capped at nlist)
    a = p.act(frame(ds, 33), ds.states[33])
    assert np.isfinite(a).all() and len(p.explain()) == p.vinn_options.k
