"""Two gloo processes (torch.multiprocessing spawn) keep identical weights; gathers are exact."""

import dataclasses
import socket

import pytest
import torch
import torch.multiprocessing as mp

from holodex_cli.models.ssl.mocov3 import infonce_loss
from holodex_cli.models.ssl.simclr import nt_xent_loss
from holodex_cli.models.ssl.vicreg import vicreg_loss
from tests.models.conftest import tiny_config

ALGOS = ("byol", "simclr", "vicreg", "mocov3")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _inputs():
    g = torch.Generator().manual_seed(0)
    return torch.randn(8, 6, generator=g), torch.randn(8, 6, generator=g)


def _worker(rank: int, world: int, port: int, configs: list, out_dir: str) -> None:
    import torch.distributed as dist

    from holodex_cli.models import distributed
    from holodex_cli.models.trainer import train_encoder

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank,
                            world_size=world)
    report = {}
    # gather with gradient: y is every rank's x; d(sum_r loss_r)/dx lands on each rank's slice
    x = torch.full((2, 3), rank + 1.0, requires_grad=True)
    y = distributed.gather(x)
    (y * (rank + 1)).sum().backward()
    report["gathered"], report["grad"] = y.detach(), x.grad
    # losses on this rank's half of a batch
    z1, z2 = _inputs()
    half = slice(rank * 4, rank * 4 + 4)
    report["loss_nt_xent"] = nt_xent_loss(z1[half], z2[half], 0.2).item()
    report["loss_vicreg"] = vicreg_loss(z1[half], z2[half]).item()
    report["loss_infonce"] = infonce_loss(z1[half], z2[half], 1.0).item()
    for cfg in configs:
        result = train_encoder(cfg)
        report[cfg.algo] = {"state": result.method.state_dict(), "wrote": result.out is not None}
    torch.save(report, f"{out_dir}/rank{rank}.pt")
    dist.destroy_process_group()


@pytest.fixture(scope="module")
def reports(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("ddp")
    configs = [tiny_config(tiny_dataset, out / algo, algo, steps=3, batch_size=4) for algo in ALGOS]
    mp.spawn(_worker, args=(2, _free_port(), configs, str(out)), nprocs=2, join=True)
    return out, [torch.load(out / f"rank{r}.pt", weights_only=False) for r in (0, 1)], configs


@pytest.mark.slow
def test_two_gloo_ranks_stay_in_sync_for_every_method(reports):
    out, (r0, r1), configs = reports
    for cfg in configs:
        a, b = r0[cfg.algo]["state"], r1[cfg.algo]["state"]
        assert set(a) == set(b)
        unequal = [k for k in a if not torch.equal(a[k], b[k])]
        assert not unequal, (cfg.algo, unequal[:5])
        # and they trained: the weights moved away from the seed's initialisation
        torch.manual_seed(cfg.seed)
        from holodex_cli.models.backbones import build_backbone

        init = build_backbone("small").state_dict()
        assert not torch.equal(a["online.backbone.features.0.weight"], init["features.0.weight"])
        assert r0[cfg.algo]["wrote"] and not r1[cfg.algo]["wrote"]  # only rank 0 writes
        assert (out / cfg.algo / "manifest.json").is_file()


@pytest.mark.slow
def test_gather_concatenates_and_sums_gradients_across_ranks(reports):
    _, (r0, r1), _ = reports
    expected = torch.cat([torch.full((2, 3), 1.0), torch.full((2, 3), 2.0)])
    assert torch.equal(r0["gathered"], expected) and torch.equal(r1["gathered"], expected)
    assert torch.equal(r0["grad"], torch.full((2, 3), 3.0))  # 1 (rank 0's loss) + 2 (rank 1's)


@pytest.mark.slow
def test_losses_over_ranks_equal_the_single_process_loss_on_the_global_batch(reports):
    _, (r0, r1), _ = reports
    z1, z2 = _inputs()
    assert (r0["loss_nt_xent"] + r1["loss_nt_xent"]) / 2 == pytest.approx(nt_xent_loss(z1, z2, 0.2).item(), rel=1e-5)
    assert (r0["loss_vicreg"] + r1["loss_vicreg"]) / 2 == pytest.approx(vicreg_loss(z1, z2).item(), rel=1e-5)
    assert (r0["loss_infonce"] + r1["loss_infonce"]) / 2 == pytest.approx(infonce_loss(z1, z2, 1.0).item(), rel=1e-5)


def test_configs_pickle_for_spawn(tiny_dataset, tmp_path):
    import pickle

    cfg = tiny_config(tiny_dataset, tmp_path / "e", "simclr")
    assert dataclasses.asdict(pickle.loads(pickle.dumps(cfg))) == dataclasses.asdict(cfg)
