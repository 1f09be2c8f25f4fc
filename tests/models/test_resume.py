import contextlib
import json

import pytest
import torch

from holodex_cli.errors import UsageError
from holodex_cli.models.checkpoint import checkpoint_dir, list_checkpoints
from holodex_cli.models.trainer import train_encoder
from tests.models.conftest import replace, tiny_config


class _Interrupt:
    """A progress factory that raises KeyboardInterrupt once ``limit`` images were reported."""

    def __init__(self, limit: int):
        self.limit, self.done = limit, 0

    @contextlib.contextmanager
    def __call__(self, description="", total=None, unit="it"):
        outer = self

        class Task:
            def advance(self, amount=1, **fields):
                if description.startswith("train"):
                    outer.done += amount
                    if outer.done >= outer.limit:
                        raise KeyboardInterrupt

            def set_total(self, total):
                pass

        yield Task()


@pytest.mark.parametrize("algo", ["byol", "vicreg"])
def test_resume_equals_an_uninterrupted_run(tiny_dataset, tmp_path, algo):
    cfg = tiny_config(tiny_dataset, tmp_path / "full", algo, steps=8, checkpoint_every=3,
                      epochs=None, lr=1e-3)
    full = train_encoder(cfg)

    cut = replace(cfg, out=str(tmp_path / "cut"))
    with pytest.raises(KeyboardInterrupt):
        train_encoder(cut, progress=_Interrupt(limit=5 * 8))  # stops after step 5
    assert not (tmp_path / "cut").exists()
    assert [p.name for p in list_checkpoints(checkpoint_dir(cut.out))] == ["step_00000003.pt"]

    resumed = train_encoder(replace(cut, resume=True))
    a, b = full.method.state_dict(), resumed.method.state_dict()  # backbone, heads, EMA target
    assert set(a) == set(b) and all(torch.equal(a[k], b[k]) for k in a)
    curve = lambda d: json.loads((d / "curve.json").read_text())  # noqa: E731
    ca, cb = curve(tmp_path / "full"), curve(tmp_path / "cut")
    assert [r["loss"] for r in ca["train"]] == [r["loss"] for r in cb["train"]]
    assert [v["mse"] for v in ca["validation"]] == [v["mse"] for v in cb["validation"]]
    assert torch.load(tmp_path / "full" / "backbone.pt", weights_only=True).keys() == \
        torch.load(tmp_path / "cut" / "backbone.pt", weights_only=True).keys()
    assert not checkpoint_dir(cut.out).exists()  # removed after success


def test_resume_refuses_a_run_with_other_options(tiny_dataset, tmp_path):
    cfg = tiny_config(tiny_dataset, tmp_path / "enc", "simclr", steps=6, checkpoint_every=2)
    with pytest.raises(KeyboardInterrupt):
        train_encoder(cfg, progress=_Interrupt(limit=3 * 8))
    with pytest.raises(UsageError, match=r"`resume`: options differ from the checkpointed run "
                                         r"\(lr: 0.0003 -> 0.001\)"):
        train_encoder(replace(cfg, resume=True, lr=1e-3))
    # without a checkpoint --resume starts from scratch
    fresh = train_encoder(replace(cfg, out=str(tmp_path / "other"), resume=True, steps=2))
    assert fresh.steps == 2


def test_keep_checkpoints_leaves_the_final_state(tiny_dataset, tmp_path):
    cfg = tiny_config(tiny_dataset, tmp_path / "enc", "mocov3", steps=4, checkpoint_every=2,
                      keep_checkpoints=True)
    train_encoder(cfg)
    names = [p.name for p in list_checkpoints(checkpoint_dir(cfg.out))]
    assert names == ["step_00000002.pt", "step_00000004.pt"]
    ckpt = torch.load(checkpoint_dir(cfg.out) / names[-1], weights_only=False)
    assert ckpt["step"] == 4 and {"method", "optimizer", "rng", "curve"} <= set(ckpt)
    assert any(k.startswith("target.") for k in ckpt["method"])  # the momentum encoder
