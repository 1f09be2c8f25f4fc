"""``train-encoder --algo random``: the untrained encoder, written like a trained one.

Same seed -> same weights (and exactly the weights training starts from), same spec and
normalisation as a trained encoder, one held-out validation, training options refused, the
registry and the sweep's one path for it, and the whole way through build-index, export and
the runtime (ONNX and torch). Also: ``--pretrained`` takes a torchvision resnet18 state dict.
"""

import json

import numpy as np
import pytest
import torch

from holodex_cli.errors import EXIT_USAGE, InputError, UsageError
from holodex_cli.io.dataset import Dataset
from holodex_cli.models.backbones import build_backbone, load_pretrained
from holodex_cli.models.embed import embed
from holodex_cli.models.encoder_store import load_encoder
from holodex_cli.models.ssl import (BASELINES, METHODS, RANDOM, encoder_algos, method_class,
                                    method_label)
from holodex_cli.models.ssl.random_init import random_init_backbone, training_only_settings
from holodex_cli.models.train_config import TrainConfig
from holodex_cli.models.trainer import train_encoder
from holodex_cli.registry import load
from tests.models.conftest import tiny_config


def random_config(dataset, out, **overrides) -> TrainConfig:
    """tiny_config without the training-only settings it sets (batch size, steps, heads)."""
    base = dict(steps=None, batch_size=32, method_options={})
    base.update(overrides)
    return tiny_config(dataset, out, RANDOM, **base)


def same_state(a: dict, b: dict) -> bool:
    return set(a) == set(b) and all(torch.equal(a[k], b[k]) for k in a)


def test_same_seed_same_weights_and_they_are_the_start_of_training(tiny_dataset, tmp_path):
    a = train_encoder(random_config(tiny_dataset, tmp_path / "a", seed=5))
    b = train_encoder(random_config(tiny_dataset, tmp_path / "b", seed=5))
    c = train_encoder(random_config(tiny_dataset, tmp_path / "c", seed=6))
    wa, wb, wc = (torch.load(r.out / "backbone.pt", weights_only=True) for r in (a, b, c))
    assert same_state(wa, wb) and not same_state(wa, wc)
    assert same_state(wa, random_init_backbone("small", 5).state_dict())
    # a BYOL run with the same seed starts from these weights: its "untrained encoder" figure is
    # the random encoder's own held-out error, to the bit
    byol = train_encoder(tiny_config(tiny_dataset, tmp_path / "byol", "byol", seed=5, steps=1))
    assert byol.validation["baseline"]["mse_at_k"] == a.validation["last"]["mse_at_k"]
    assert byol.validation["baseline"]["mse"] == a.validation["baseline"]["mse"]


def test_manifest_spec_and_one_validation_like_a_trained_encoder(tiny_dataset, tmp_path):
    result = train_encoder(random_config(tiny_dataset, tmp_path / "rnd"))
    trained = train_encoder(tiny_config(tiny_dataset, tmp_path / "byol", "byol", steps=2))
    assert result.final_loss is None and result.steps == 0 and result.method is None
    backbone, spec, manifest = load_encoder(result.out)
    _, trained_spec, trained_manifest = load_encoder(trained.out)
    # the same architecture, input size, cameras, preprocessing and normalisation
    for field in ("arch", "image_size", "feature_dim", "cameras", "mean", "std", "channel_order",
                  "camera_preprocess"):
        assert getattr(spec, field) == getattr(trained_spec, field), field
    assert spec.algo == "random" and manifest["method"] == {"name": "random", "options": {}}
    assert manifest["training"]["steps"] == 0 and manifest["training"]["final_loss"] is None
    cfg = manifest["config"]
    assert cfg["algo"] == "random" and cfg["episodes"] == [0, 1, 2] and cfg["val_episodes"] == [3]
    assert cfg["epochs"] is None and cfg["steps"] is None and cfg["lr"] is None
    # the held-out action error, once, at step 0, as the trained encoder's per-epoch rows
    last, base = manifest["validation"]["last"], manifest["validation"]["baseline"]
    assert last["step"] == 0 and last["k"] == 5 == trained_manifest["validation"]["last"]["k"]
    assert last["mse_at_k"] == last["baseline_mse_at_k"] == base["mse_at_k"]
    assert base["encoder"] == "random-init" and base["num_train"] == 48 and base["num_queries"] == 16
    assert set(last) == set(trained_manifest["validation"]["last"])
    curve = json.loads((result.out / "curve.json").read_text())
    assert [v["step"] for v in curve["validation"]] == [0] and curve["baseline"] == base
    rows = (result.out / "curve.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("0,0.0,,")
    assert float(rows[1].split(",")[5]) == pytest.approx(last["mse_at_k"])
    # the saved backbone embeds exactly as the validation's did: the figure is the artefact's
    ds = Dataset.open(tiny_dataset)
    frames = np.asarray(ds.images("cam_1")[ds.rows([3])])
    np.testing.assert_array_equal(embed(backbone, spec, frames),
                                  embed(random_init_backbone("small", 0).eval(), spec, frames))


def test_without_held_out_episodes_it_still_writes_and_records_no_validation(tiny_dataset, tmp_path):
    result = train_encoder(random_config(tiny_dataset, tmp_path / "rnd", val_episodes=[]))
    manifest = json.loads((result.out / "manifest.json").read_text())
    assert manifest["validation"] == {"last": None, "baseline": None}
    assert manifest["config"]["episodes"] == [0, 1, 2, 3]


@pytest.mark.parametrize("change, field", [
    ({"epochs": 2}, "epochs"), ({"steps": 5}, "steps"), ({"lr": 0.1}, "lr"),
    ({"optimizer": "sgd"}, "optimizer"), ({"augment": "vinn"}, "augment"),
    ({"batch_size": 8}, "batch_size"), ({"method_options": {"proj_dim": 8}}, "method_options"),
    ({"resume": True}, "resume"), ({"keep_checkpoints": True}, "keep_checkpoints"),
    ({"lr_schedule": "constant"}, "lr_schedule"), ({"warmup_steps": 3}, "warmup_steps"),
    ({"weight_decay": 0.1}, "weight_decay"),
])
def test_training_only_settings_are_refused_naming_them(tiny_dataset, tmp_path, change, field):
    out = tmp_path / "rnd"
    with pytest.raises(UsageError) as e:
        train_encoder(random_config(tiny_dataset, out, **change))
    assert f"`{field}`" in str(e.value) and "untrained encoder" in str(e.value)
    assert not out.exists()


def test_pretrained_is_refused_and_bookkeeping_is_ignored(tiny_dataset, tmp_path):
    weights = tmp_path / "w.pt"
    torch.save(build_backbone("small").state_dict(), weights)
    with pytest.raises(UsageError, match="`pretrained` cannot apply"):
        train_encoder(random_config(tiny_dataset, tmp_path / "p", pretrained=str(weights)))
    # several at once: one line naming them all
    with pytest.raises(UsageError, match=r"`epochs`, `lr` cannot apply; drop them"):
        train_encoder(random_config(tiny_dataset, tmp_path / "p", epochs=3, lr=0.1))
    # no steps to checkpoint, validate or log between: these change nothing
    out = tmp_path / "ok"
    plain = train_encoder(random_config(tiny_dataset, tmp_path / "plain"))
    result = train_encoder(random_config(tiny_dataset, out, checkpoint_every=1, val_every=0,
                                         log_every=3))
    assert not (tmp_path / "ok.ckpt").exists()
    assert result.validation["last"]["mse_at_k"] == plain.validation["last"]["mse_at_k"]
    assert training_only_settings(random_config(tiny_dataset, out)) == []


def test_registry_lists_random_beside_the_ssl_methods():
    assert encoder_algos() == [*METHODS, "random"] and RANDOM not in METHODS
    assert method_label("random") == "random-init encoder"
    assert load(BASELINES[RANDOM].target) is random_init_backbone
    with pytest.raises(UsageError, match="untrained encoder, not an SSL method"):
        method_class("random")
    with pytest.raises(UsageError, match="unknown algorithm 'swav'; choose one of byol, simclr, "
                                         "vicreg, mocov3, random"):
        train_encoder(TrainConfig(dataset="nowhere", out="nowhere2", algo="swav"))


def _cli(capsys, *args):
    from tests.commands.cli import run

    return run(capsys, "train-encoder", *args, quiet=False)


def test_cli_writes_it_in_one_line_and_refuses_training_flags(tiny_dataset, tmp_path, capsys):
    common = [str(tiny_dataset), "--algo", "random", "--backbone", "small", "--image-size", "32",
              "--threads", "1", "--device", "cpu", "--precision", "fp32"]
    rc, out, err = _cli(capsys, *common, "--out", str(tmp_path / "enc"), "--seed", "3")
    assert rc == 0, err
    assert out.startswith(f"wrote {tmp_path / 'enc'}: untrained small (random init, seed 3, "
                          "no training); held-out action MSE")
    rc, out, err = _cli(capsys, *common, "--out", str(tmp_path / "bad"), "--epochs", "4",
                        "--opt", "proj_dim=8")
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert rc == EXIT_USAGE and out == "" and len(errors) == 1
    assert "--epochs, --opt cannot apply" in errors[0] and not (tmp_path / "bad").exists()
    rc, out, _ = _cli(capsys, "--help")
    assert rc == 0 and "or random: the untrained encoder" in " ".join(out.split())


# -- the sweep: one path for the random-init encoder ------------------------------------------------
def test_ablation_accepts_random_without_a_second_group():
    from holodex_cli.ablation import SweepConfig
    from holodex_cli.ablation.config import head_options, parse_algos
    from holodex_cli.ablation.grid import build_groups

    assert parse_algos("byol,random") == ["byol", "random"]
    assert head_options(["byol", "random"], 32) == {
        "byol": {"proj_hidden_dim": 32, "pred_hidden_dim": 32}}
    sizes = [(1, "1"), (4, "all")]
    with_random = build_groups(SweepConfig(algos=["byol", "random"], seeds=2), sizes)
    without = build_groups(SweepConfig(algos=["byol"], seeds=2), sizes)
    ids = [c.id for g in with_random for c in g.cells]
    assert len(ids) == len(set(ids))  # no cell twice
    assert ids == [c.id for g in without for c in g.cells]
    assert {g.kind for g in with_random if g.algo == "random"} == {"reference"}


def test_sweep_saves_the_reference_encoder_it_scores(tmp_path):
    from holodex_cli.ablation import SweepConfig, load_sweep, run_sweep
    from holodex_cli.ablation.adapters import random_encoder
    from holodex_cli.ablation.protocol import derived_seed
    from tests.synthetic import make_dataset

    ds = make_dataset(tmp_path / "ds", episodes=5, frames=12, size=32, state_dim=4, seed=1)
    common = dict(policies=["vinn"], demos=["all"], seeds=1, k=[1, 3], backbone="small",
                  image_size=32, encoder_steps=2, encoder_batch_size=16, sim_episodes=0,
                  method_options={"byol": {"proj_hidden_dim": 32, "pred_hidden_dim": 32}})
    run_sweep(tmp_path / "ds", tmp_path / "a", SweepConfig(algos=["random"], **common))
    run_sweep(tmp_path / "ds", tmp_path / "b", SweepConfig(algos=["byol"], **common))
    a = {c["id"]: c for c in load_sweep([tmp_path / "a"]).cells}
    b = {c["id"]: c for c in load_sweep([tmp_path / "b"]).cells}
    assert set(a) == {"s0-vinn-random-d4", "s0-mean-none-d4"}
    assert a["s0-vinn-random-d4"]["mse_by_k"] == b["s0-vinn-random-d4"]["mse_by_k"]  # one path
    assert not (tmp_path / "b" / "encoders" / "random-s0").exists()  # saved only when named
    backbone, spec, manifest = load_encoder(tmp_path / "a" / "encoders" / "random-s0")
    assert manifest["method"]["name"] == "random" and spec.algo == "random"
    assert manifest["method"]["init_seed"] == derived_seed(0, "random-encoder")
    ref, ref_spec = random_encoder("small", 32, ["cam_1"], ds, derived_seed(0, "random-encoder"),
                                   spec.mean, spec.std)
    assert same_state(backbone.state_dict(), ref.state_dict())


# -- end to end: random encoder -> build-index -> export -> runtime ---------------------------------
def test_random_encoder_goes_through_index_export_and_both_runtimes(tmp_path):
    from holodex_cli.knn.build import build_index
    from holodex_cli.knn.export import export_policy
    from holodex_cli.knn.index_store import IndexConfig
    from holodex_cli.runtime import Policy
    from tests.synthetic import make_dataset

    ds = make_dataset(tmp_path / "ds", episodes=4, frames=10, size=32, seed=2)
    enc = train_encoder(random_config(tmp_path / "ds", tmp_path / "enc")).out
    build_index(tmp_path / "ds", enc, tmp_path / "idx", IndexConfig(episodes=[0, 1, 2]))
    export_policy(tmp_path / "idx", tmp_path / "pol", {"k": 1, "weighting": "nearest",
                                                       "min_step": 0.0, "buffer": 0})
    onnx, eager = (Policy.load(tmp_path / "pol", backend=b) for b in ("onnx", "torch"))
    assert (onnx.runtime.backend, eager.runtime.backend) == ("onnx", "torch")
    backbone, spec, _ = load_encoder(enc)
    nxt = ds.next_indices()
    for row in (0, 13, 29):  # indexed frames: each retrieves itself and replays its demo step
        image = np.array(ds.images("cam_1")[row])
        np.testing.assert_allclose(eager.embed({"cam_1": image}), embed(backbone, spec, image[None])[0],
                                   rtol=1e-5, atol=1e-5)
        for p in (onnx, eager):
            p.reset()
            action = p.act({"cam_1": image}, ds.states[row])
            (why,) = p.explain()
            assert why["row"] == row and why["distance"] < 1e-4
            np.testing.assert_allclose(action, ds.states[nxt[row]].astype(np.float64)
                                       - ds.states[row].astype(np.float64), atol=1e-6)
    held_out = int(ds.rows([3])[4])  # a frame the index never saw: both runtimes agree
    image = np.array(ds.images("cam_1")[held_out])
    for p in (onnx, eager):
        p.reset()
    np.testing.assert_array_equal(onnx.act({"cam_1": image}, ds.states[held_out]),
                                  eager.act({"cam_1": image}, ds.states[held_out]))
    assert onnx.explain()[0]["row"] == eager.explain()[0]["row"]


# -- --pretrained: a torchvision state dict as torchvision caches it ----------------------------------
def test_pretrained_loads_a_torchvision_resnet18_state_dict(tmp_path):
    """A file like ``$TORCH_HOME/hub/checkpoints/resnet18-f37072fd.pth`` (README): torchvision's
    own resnet18 state dict, classifier included; made here from an untrained model."""
    import torchvision

    torch.manual_seed(11)
    source = torchvision.models.resnet18(weights=None)
    path = tmp_path / "hub" / "checkpoints" / "resnet18-f37072fd.pth"
    path.parent.mkdir(parents=True)
    torch.save(source.state_dict(), path)
    backbone = build_backbone("resnet18")
    load_pretrained(backbone, path)
    want = {k: v for k, v in source.state_dict().items() if not k.startswith("fc.")}
    assert same_state(backbone.state_dict(), want)
    x = torch.randn(2, 3, 64, 64)
    source.fc = torch.nn.Identity()
    with torch.no_grad():
        torch.testing.assert_close(backbone.eval()(x), source.eval()(x))
    with pytest.raises(InputError, match="weights do not match the backbone; missing keys: "
                                         "layer1.2.bn1.bias"):
        load_pretrained(build_backbone("resnet34"), path)  # resnet18's file for resnet34


def test_quickstart_with_random_is_a_sweep_of_the_reference_alone():
    from holodex_cli.ablation.grid import build_groups
    from holodex_cli.quickstart import QuickstartConfig

    sweep = QuickstartConfig(algo="random").validate().sweep_config(["cam_1"])
    assert sweep.algos == ["random"] and sweep.method_options == {}  # no heads to size
    groups = build_groups(sweep.validate(), [(24, "all")])
    assert [g.kind for g in groups] == ["bc", "reference"]
    assert "s0-vinn-random-d24" in {c.id for g in groups for c in g.cells}
