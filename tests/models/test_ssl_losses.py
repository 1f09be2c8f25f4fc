import math

import pytest
import torch
from torch import nn

from holodex_cli.errors import UsageError
from holodex_cli.models.backbones import SmallCNN
from holodex_cli.models.ssl import METHODS, build_method
from holodex_cli.models.ssl.byol import byol_loss
from holodex_cli.models.ssl.momentum import cosine_tau, ema_update, make_target
from holodex_cli.models.ssl.mocov3 import infonce_loss
from holodex_cli.models.ssl.simclr import nt_xent_loss
from holodex_cli.models.ssl.vicreg import covariance_loss, variance_loss, vicreg_loss


@pytest.mark.parametrize("n", [2, 8, 33])
@pytest.mark.parametrize("temperature", [0.1, 0.5])
def test_nt_xent_equals_log_2n_minus_1_on_identical_embeddings(n, temperature):
    z = torch.randn(1, 16).expand(n, 16)
    assert nt_xent_loss(z, z, temperature).item() == pytest.approx(math.log(2 * n - 1), rel=1e-5)


def test_nt_xent_hand_computed_on_orthogonal_pairs():
    # pairs equal, different pairs orthogonal: each anchor sees its positive at cos 1 and
    # 2N-2 negatives at cos 0
    n, t = 4, 0.5
    z = torch.eye(n)
    expected = -math.log(math.exp(1 / t) / (math.exp(1 / t) + (2 * n - 2)))
    assert nt_xent_loss(z, z.clone(), t).item() == pytest.approx(expected, rel=1e-5)


def test_nt_xent_falls_when_positives_align():
    torch.manual_seed(0)
    z1 = torch.randn(16, 8)
    assert nt_xent_loss(z1, z1 + 0.01 * torch.randn(16, 8)) < nt_xent_loss(z1, torch.randn(16, 8))


def test_byol_loss_zero_for_identical_and_4_for_opposite_vectors():
    p = torch.randn(10, 32)
    assert byol_loss(p, p.clone()).item() == pytest.approx(0.0, abs=1e-6)
    assert byol_loss(p, 3.0 * p).item() == pytest.approx(0.0, abs=1e-6)  # scale-free
    assert byol_loss(p, -p).item() == pytest.approx(4.0, rel=1e-6)
    assert byol_loss(torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 2.0]])).item() == pytest.approx(2.0)


def test_byol_loss_gives_no_gradient_to_the_target():
    p = torch.randn(4, 8, requires_grad=True)
    z = torch.randn(4, 8, requires_grad=True)
    byol_loss(p, z).backward()
    assert p.grad is not None and z.grad is None


def test_vicreg_variance_term_is_zero_when_every_std_is_at_least_one():
    torch.manual_seed(0)
    x = torch.randn(256, 16)
    x = (x - x.mean(0)) / x.std(0) * torch.linspace(1.0, 3.0, 16)  # std exactly 1..3 per dim
    assert variance_loss(x).item() == 0.0
    collapsed = torch.ones(64, 16)
    assert variance_loss(collapsed).item() == pytest.approx(1 - math.sqrt(1e-4), rel=1e-6)


def test_vicreg_covariance_hand_computed():
    x = torch.tensor([[1.0, 2.0], [-1.0, -2.0], [1.0, 2.0], [-1.0, -2.0]])
    # centred already; cov = X^T X / (n-1) = [[4/3, 8/3], [8/3, 16/3]]; off-diag^2 sum / d
    assert covariance_loss(x).item() == pytest.approx(2 * (8 / 3) ** 2 / 2, rel=1e-6)
    decorrelated = torch.tensor([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    assert covariance_loss(decorrelated).item() == pytest.approx(0.0, abs=1e-7)


def test_vicreg_loss_is_the_weighted_sum_25_25_1():
    torch.manual_seed(1)
    x, y = torch.randn(32, 8), torch.randn(32, 8)
    inv = torch.nn.functional.mse_loss(x, y)
    var = (variance_loss(x) + variance_loss(y)) / 2
    cov = covariance_loss(x) + covariance_loss(y)
    assert vicreg_loss(x, y).item() == pytest.approx((25 * inv + 25 * var + cov).item(), rel=1e-6)


def test_infonce_hand_computed_and_scaled_by_2t():
    n, t = 5, 1.0
    q = torch.eye(n)
    expected = -math.log(math.e / (math.e + n - 1)) * 2 * t
    assert infonce_loss(q, q.clone(), t).item() == pytest.approx(expected, rel=1e-6)
    t2 = 0.2
    expected2 = -math.log(math.exp(1 / t2) / (math.exp(1 / t2) + n - 1)) * 2 * t2
    assert infonce_loss(q, q.clone(), t2).item() == pytest.approx(expected2, rel=1e-6)


def test_cosine_tau_schedule_values():
    assert cosine_tau(0, 100, 0.99) == pytest.approx(0.99)
    assert cosine_tau(50, 100, 0.99) == pytest.approx(1 - 0.01 / 2)
    assert cosine_tau(100, 100, 0.99) == pytest.approx(1.0)
    k, total, base = 30, 100, 0.996
    assert cosine_tau(k, total, base) == pytest.approx(
        1 - (1 - base) * (math.cos(math.pi * k / total) + 1) / 2)


def test_ema_update_formula_on_parameters_and_copy_of_buffers():
    torch.manual_seed(0)
    online = nn.Sequential(nn.Linear(4, 3), nn.BatchNorm1d(3))
    target = make_target(online)
    assert all(not p.requires_grad for p in target.parameters())
    with torch.no_grad():
        for p in online.parameters():
            p.add_(torch.randn_like(p))
    online(torch.randn(8, 4))  # moves the BN running statistics
    before = [p.clone() for p in target.parameters()]
    ema_update(target, online, 0.9)
    for b, t, o in zip(before, target.parameters(), online.parameters()):
        assert torch.allclose(t, 0.9 * b + 0.1 * o, rtol=1e-6, atol=1e-7)
    for tb, ob in zip(target.buffers(), online.buffers()):
        assert torch.equal(tb, ob)


def test_heads_are_sized_from_the_backbone_and_follow_the_papers():
    bb = SmallCNN(width=8, feature_dim=24)
    byol = build_method("byol", bb)
    assert byol.online.head[0].in_features == 24
    assert byol.online.head[0].out_features == 4096 and byol.online.head[-1].out_features == 256
    assert byol.predictor[0].in_features == 256 and byol.predictor[-1].out_features == 256
    moco = build_method("mocov3", SmallCNN(width=8, feature_dim=24))
    last_bn = moco.online.head[-1]
    assert isinstance(last_bn, nn.BatchNorm1d) and not last_bn.affine
    assert all(m.bias is None for m in moco.modules() if isinstance(m, nn.Linear))
    vic = build_method("vicreg", SmallCNN(width=8, feature_dim=24), {"proj_hidden_dim": 64})
    linears = [m for m in vic.online.head if isinstance(m, nn.Linear)]
    assert [m.out_features for m in linears] == [64, 64, 8192] and linears[-1].bias is None
    simclr = build_method("simclr", SmallCNN(width=8, feature_dim=24))
    assert simclr.online.head[0].out_features == 24 and simclr.online.head[-1].out_features == 128
    assert simclr.resolved_options() == {"proj_hidden_dim": 24, "proj_dim": 128, "temperature": 0.2}


def test_registry_has_the_four_methods_and_rejects_unknown_options():
    assert sorted(METHODS) == ["byol", "mocov3", "simclr", "vicreg"]
    with pytest.raises(UsageError, match=r"byol has no option\(s\) temprature; its options: .*tau_base"):
        build_method("byol", SmallCNN(), {"temprature": 0.1})
    with pytest.raises(UsageError, match="unknown algorithm 'swav'"):
        build_method("swav", SmallCNN())


def test_momentum_methods_update_the_target_after_each_step():
    torch.manual_seed(0)
    for name in ("byol", "mocov3"):
        m = build_method(name, SmallCNN(width=8, feature_dim=16),
                         {"proj_hidden_dim": 16, "proj_dim": 8, "pred_hidden_dim": 16})
        opt = torch.optim.SGD([p for p in m.parameters() if p.requires_grad], lr=0.5)
        x1, x2 = torch.randn(6, 3, 16, 16), torch.randn(6, 3, 16, 16)
        t_before = [p.clone() for p in m.target.parameters()]
        loss = m(x1, x2)
        opt.zero_grad()
        loss.backward()
        assert all(p.grad is None for p in m.target.parameters())
        opt.step()
        m.on_step_end(0, 10)
        tau = cosine_tau(0, 10, 0.99)
        for b, t, o in zip(t_before, m.target.parameters(), m.online.parameters()):
            assert torch.allclose(t, tau * b + (1 - tau) * o, rtol=1e-6, atol=1e-7)
