"""Library callers (not only the CLI) get the output-over-inputs refusal (issue 11)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from holodex_cli.errors import EXIT_USAGE, UsageError
from holodex_cli.knn.build import build_index
from holodex_cli.models.backbones import build_backbone
from holodex_cli.models.encoder_store import EncoderSpec
from holodex_cli.models.train_output import write_encoder
from holodex_cli.models.trainer import train_encoder
from tests.knn.helpers import make_encoder
from tests.models.conftest import tiny_config
from tests.synthetic import make_dataset


def snapshot(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("libout")
    ds = make_dataset(root / "ds", episodes=2, frames=6, size=32)
    make_encoder(root / "enc", ds)
    return root, ds


def _refused(fn, *roots: Path, match: str = "the input"):
    before = [snapshot(r) for r in roots]
    with pytest.raises(UsageError, match=match) as e:
        fn()
    assert e.value.exit_code == EXIT_USAGE
    assert [snapshot(r) for r in roots] == before  # nothing changed, nothing deleted


def test_build_index_refuses_an_out_over_its_dataset_or_encoder(built):
    root, ds = built
    for out, how in ((root / "ds", "is"), (root / "enc", "is"), (root / "ds" / "index", "lies inside"),
                     (root, "contains")):
        _refused(lambda: build_index(ds.path, root / "enc", out, overwrite=True), root / "ds",
                 root / "enc", match=f"{how} the input")


def test_train_encoder_refuses_before_training(built, monkeypatch):
    root, ds = built
    import holodex_cli.models.trainer as trainer

    monkeypatch.setattr(trainer, "_Run", lambda *a, **k: pytest.fail("training started"))
    for out in (root / "ds", root / "ds" / "enc"):
        cfg = tiny_config(ds.path, out, overwrite=True)
        _refused(lambda: train_encoder(cfg), root / "ds")
    weights = root / "pretrained.pt"
    torch.save(build_backbone("small").state_dict(), weights)
    cfg = tiny_config(ds.path, weights, overwrite=True, pretrained=str(weights))
    _refused(lambda: train_encoder(cfg), root / "ds", match="is the input")


def test_train_encoder_refuses_a_checkpoint_directory_over_its_dataset(tmp_path, monkeypatch):
    import holodex_cli.models.trainer as trainer
    from holodex_cli.models.checkpoint import checkpoint_dir

    out = tmp_path / "enc"
    ds = make_dataset(checkpoint_dir(out), episodes=1, frames=4, size=32)  # OUT.ckpt is the dataset
    monkeypatch.setattr(trainer, "_Run", lambda *a, **k: pytest.fail("training started"))
    _refused(lambda: train_encoder(tiny_config(ds.path, out)), ds.path,
             match="checkpoint directory .* is the input")


def test_write_encoder_refuses_an_out_over_its_inputs(built):
    root, ds = built
    bb = build_backbone("small")
    spec = EncoderSpec(arch="small", image_size=32, feature_dim=bb.feature_dim, cameras=["cam_1"],
                       mean=[0.5] * 3, std=[0.25] * 3)
    cfg = tiny_config(ds.path, root / "ds")
    for out in (root / "ds", root / "ds" / "sub"):
        _refused(lambda: write_encoder(out, True, bb, spec, cfg, method={}, training={},
                                       validation={}, train_rows=[], val_rows=[], baseline=None,
                                       command="test", inputs={"dataset": str(ds.path)}),
                 root / "ds")


def test_library_build_index_still_writes_beside_its_inputs(built, tmp_path):
    root, ds = built
    summary = build_index(ds.path, root / "enc", tmp_path / "index")
    assert summary["rows"] == 12 and (tmp_path / "index" / "manifest.json").is_file()
