"""End to end: a frame recorded in an MCAP, ingested with a crop and a resize, is what the
ONNX runtime makes of the same raw camera image (within 1 grey level)."""

import numpy as np
import pytest
import torch

from holodex_cli.io.ingest import IngestConfig, ingest
from holodex_cli.io.dataset import Dataset
from holodex_cli.bundle.vinn import write_vinn_bundle
from holodex_cli.vinn_core.faiss_index import make_faiss_index
from holodex_cli.vinn_core.retrieval import VinnOptions, next_rows
from holodex_cli.models.backbones import build_backbone
from holodex_cli.models.encoder_store import EncoderSpec, camera_preprocess_from_dataset
from holodex_cli.runtime import Policy
from tests.io import recordings
from tests.io.recordings import Cam, Spec, frame_number, write_recording

pytest.importorskip("onnxruntime")
H, W = 30, 40


def textured(i, h, w):
    """frame_rgb's colour code (frame number in R, G) plus a fixed texture in B, so that the
    resize is not trivial."""
    img = recordings._flat_rgb(i, h, w)
    yy, xx = np.mgrid[:h, :w]
    img[..., 2] = (37 * xx + 91 * yy + (xx * yy) % 23).astype(np.uint8)
    return img


def test_a_recorded_frame_through_ingest_equals_the_runtimes(tmp_path, monkeypatch):
    monkeypatch.setattr(recordings, "_flat_rgb", recordings.frame_rgb, raising=False)
    monkeypatch.setattr(recordings, "frame_rgb", textured)
    write_recording(tmp_path / "rec.mcap", Spec(cams=[Cam(encoding="rgb8", width=W, height=H)]))
    ingest([tmp_path / "rec.mcap"], tmp_path / "ds",
           IngestConfig(crop={"cam_1": (3, 2, 34, 26)}, size=20))
    ds = Dataset.open(tmp_path / "ds")
    stored = np.asarray(ds.images("cam_1"))
    assert stored.shape[1:] == (20, 20, 3) and len(stored) >= 5
    assert stored[..., 2].std() > 10  # the texture made it through (not a flat frame)

    backbone = build_backbone("small").eval()
    spec = EncoderSpec(arch="small", image_size=16, feature_dim=backbone.feature_dim,
                       cameras=["cam_1"], mean=[0.5] * 3, std=[0.25] * 3)
    n = len(stored)
    episode = np.zeros(n, np.int32)
    tables = {"state": np.asarray(ds.states, np.float32), "next_row": next_rows(episode, 1),
              "episode": episode, "frame": np.arange(n, dtype=np.int64),
              "dataset_row": np.arange(n, dtype=np.int64), "timestamp": np.asarray(ds.timestamps)}
    emb = np.random.default_rng(0).standard_normal((n, backbone.feature_dim)).astype(np.float32)
    with torch.no_grad():
        write_vinn_bundle(tmp_path / "policy", backbone=backbone, spec=spec, cameras=["cam_1"],
                          camera_preprocess=camera_preprocess_from_dataset(ds, ["cam_1"]),
                          faiss_index=make_faiss_index(emb, "flat"), tables=tables,
                          options=VinnOptions(k=1, buffer=0, k_ahead=1),
                          joint_names=list(ds.joint_names), rate_hz=5.0)
    policy = Policy.load(tmp_path / "policy", backend="onnx")
    for row in range(n):
        # the frame number survives the crop and resize (flat R, G): which raw frame it was
        i = frame_number(stored[row])
        got = policy.frames({"cam_1": textured(i, H, W)})[0]
        assert got.shape == stored[row].shape
        assert np.abs(got.astype(int) - stored[row].astype(int)).max() <= 1, row
