"""build-index: embeddings, tables, clamping, cameras, FAISS index types, manifest."""

import json

import numpy as np
import pytest

from holodex_cli.artifacts import sha256_file
from holodex_cli.errors import IntegrityError, UsageError
from holodex_cli.knn.build import build_index
from holodex_cli.vinn_core.faiss_index import index_type_of, make_faiss_index, search_params
from holodex_cli.knn.index_store import IndexConfig, load_index
from holodex_cli.vinn_core.vinn import true_l2
from holodex_cli.models.encoder_store import load_encoder
from holodex_cli.models.embed import embed
from tests.knn.helpers import make_encoder
from tests.synthetic import make_dataset


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("build")
    ds = make_dataset(root / "ds", episodes=3, frames=12, cameras=("cam_1", "cam_2"), skip=2)
    enc = make_encoder(root / "enc", ds, cameras=("cam_1",))
    return root, ds, enc


def test_tables_and_clamping_on_an_episode_subset(setup, tmp_path):
    root, ds, enc = setup
    s = build_index(ds.path, enc, tmp_path / "idx", IndexConfig(episodes=[2, 0], k_ahead=5))
    art = load_index(tmp_path / "idx")
    assert s["rows"] == 24 and art.manifest["config"]["episodes"] == [0, 2]
    t = art.tables
    assert t["episode"].tolist() == [0] * 12 + [2] * 12
    assert t["frame"].tolist() == list(range(12)) * 2
    assert t["dataset_row"].tolist() == list(range(12)) + list(range(24, 36))
    np.testing.assert_array_equal(t["state"], ds.states[t["dataset_row"]])
    np.testing.assert_array_equal(t["timestamp"], ds.timestamps[t["dataset_row"]])
    # 5 ahead, clamped at each episode's last frame, in index-row space
    want = [min(i + 5, 11) for i in range(12)] + [min(i + 5, 11) + 12 for i in range(12)]
    assert t["next_row"].tolist() == want


def test_default_k_ahead_is_the_dataset_skip_and_embeddings_match_the_encoder(setup, tmp_path):
    root, ds, enc = setup
    build_index(ds.path, enc, tmp_path / "idx", IndexConfig(batch_size=5))
    art = load_index(tmp_path / "idx")
    assert art.manifest["config"]["k_ahead"] == 2 and art.manifest["config"]["cameras"] == ["cam_1"]
    assert art.tables["next_row"][:12].tolist() == [min(i + 2, 11) for i in range(12)]
    backbone, spec, _ = load_encoder(enc)
    want = embed(backbone, spec, np.array(ds.images("cam_1")), batch_size=36)
    np.testing.assert_allclose(art.embeddings(), want, rtol=1e-5, atol=1e-6)
    m = art.manifest
    assert m["encoder"]["weights_sha256"] == sha256_file(enc / "backbone.pt")
    assert m["encoder"]["manifest_sha256"] == sha256_file(enc / "manifest.json")
    assert m["dataset"]["manifest_sha256"] == sha256_file(ds.path / "manifest.json")
    assert m["joint_names"] == ds.joint_names and m["hz"] == ds.hz
    assert m["camera_preprocess"]["cam_1"] == {"source_height": 32, "source_width": 32, "crop": None,
                                               "height": 32, "width": 32}
    assert m["timing"]["frames_per_second"] > 0


def test_several_cameras_are_concatenated_in_order(setup, tmp_path):
    root, ds, enc = setup
    build_index(ds.path, enc, tmp_path / "idx", IndexConfig(cameras=["cam_2", "cam_1"]))
    art = load_index(tmp_path / "idx")
    backbone, spec, _ = load_encoder(enc)
    e = np.asarray(art.embeddings())
    assert e.shape == (36, 2 * spec.feature_dim) and art.manifest["cameras"] == ["cam_2", "cam_1"]
    cam2 = embed(backbone, spec, np.array(ds.images("cam_2")))
    np.testing.assert_allclose(e[:, :spec.feature_dim], cam2, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("index_type", ["hnsw", "ivf"])
def test_approximate_indices_build_and_find_each_frame(setup, tmp_path, index_type):
    root, ds, enc = setup
    build_index(ds.path, enc, tmp_path / "idx", IndexConfig(index_type=index_type))
    art = load_index(tmp_path / "idx")
    index = art.faiss_index()
    assert index_type_of(index) == index_type and index.ntotal == 36
    e = np.ascontiguousarray(art.embeddings())
    sq, ids = index.search(e, 3)
    np.testing.assert_allclose(true_l2(sq[:, 0]), 0, atol=1e-5)  # every frame finds its own image
    flat_sq = ((e[:, None] - e[None]) ** 2).sum(-1)
    np.testing.assert_allclose(sq[:, 0], flat_sq[np.arange(36), ids[:, 0]], atol=1e-6)


def test_bad_requests(setup, tmp_path):
    root, ds, enc = setup
    with pytest.raises(UsageError, match="no camera 'cam_9'"):
        build_index(ds.path, enc, tmp_path / "a", IndexConfig(cameras=["cam_9"]))
    with pytest.raises(UsageError, match="no episode"):
        build_index(ds.path, enc, tmp_path / "b", IndexConfig(episodes=[7]))
    with pytest.raises(UsageError, match="unknown index type 'annoy'"):
        build_index(ds.path, enc, tmp_path / "c", IndexConfig(index_type="annoy"))
    other = make_dataset(tmp_path / "other", episodes=1, frames=4, cameras=("wrist",))
    with pytest.raises(UsageError, match="trained on camera"):
        build_index(other.path, enc, tmp_path / "d")
    assert not (tmp_path / "a").exists() and not (tmp_path / "d").exists()


def test_altered_encoder_and_index_are_refused(setup, tmp_path):
    import shutil

    root, ds, enc = setup
    bad = tmp_path / "enc"
    shutil.copytree(enc, bad)
    m = json.loads((bad / "manifest.json").read_text())
    m["weights_sha256"] = "0" * 64
    (bad / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(IntegrityError, match="does not match the sha256"):
        build_index(ds.path, bad, tmp_path / "idx")
    build_index(ds.path, enc, tmp_path / "idx2")
    with open(tmp_path / "idx2" / "tables" / "state.npy", "r+b") as f:
        f.seek(-4, 2)
        f.write(b"\x01\x02\x03\x04")
    with pytest.raises(IntegrityError, match="tables/state.npy failed its sha256 check"):
        load_index(tmp_path / "idx2")


def test_the_auto_ivf_rule_probes_more_lists_as_they_grow():
    """The rule bench/bench_ivf.py measured: 50 frames per list; 32 probes up to 3385 lists,
    then 0.55 sqrt(nlist)."""
    from holodex_cli.vinn_core.faiss_index import auto_nlist, auto_nprobe

    assert [auto_nlist(n) for n in (1, 49, 50, 6_000, 10_000, 100_000)] == [1, 1, 1, 120, 200, 2_000]
    assert [auto_nprobe(n) for n in (1, 5, 32, 200, 2_000, 3_385, 3_386, 20_000)] == \
        [1, 5, 32, 32, 32, 32, 33, 78]


def test_auto_index_is_exact_for_small_databases_and_ivf_for_large_ones(setup, tmp_path):
    from holodex_cli.vinn_core.faiss_index import AUTO_FLAT_MAX, resolve_index_type

    root, ds, enc = setup
    build_index(ds.path, enc, tmp_path / "idx")  # the default: auto
    art = load_index(tmp_path / "idx")
    assert index_type_of(art.faiss_index()) == "flat"
    assert art.manifest["config"]["index_type"] == "flat"  # the resolved type is what is saved
    assert resolve_index_type("auto", AUTO_FLAT_MAX) == "flat"
    assert resolve_index_type("auto", AUTO_FLAT_MAX + 1) == "ivf"
    assert resolve_index_type("auto", 10_000) == "ivf"  # exact search there misses p99 <= 1 ms
    emb = np.random.default_rng(0).standard_normal((6000, 8)).astype(np.float32)
    ivf = make_faiss_index(emb, "ivf")
    assert search_params(ivf) == {"nprobe": 32, "nlist": 120}  # one list per 50 frames
    assert search_params(make_faiss_index(emb, "ivf", ivf_nlist=10, ivf_nprobe=30)) == \
        {"nprobe": 10, "nlist": 10}  # capped at the list count
    assert resolve_index_type("hnsw", 10) == "hnsw"
