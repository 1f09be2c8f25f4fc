"""The one MLP builder, for the SSL heads and BC's action head."""

import pytest
import torch
from torch import nn

from holodex_cli.models.mlp import mlp


def _kinds(net):
    return [type(m).__name__ for m in net]


def test_ssl_heads_have_batch_norm_after_each_hidden_layer():
    net = mlp([8, 16, 4])
    assert _kinds(net) == ["Linear", "BatchNorm1d", "ReLU", "Linear"]
    assert net[0].bias is not None and net[3].bias is not None


def test_a_final_batch_norm_replaces_the_output_bias():
    net = mlp([8, 16, 4], last_bn=True, last_bn_affine=False)
    assert _kinds(net)[-2:] == ["Linear", "BatchNorm1d"]
    assert net[-2].bias is None and net[-1].weight is None


def test_bc_heads_have_no_batch_norm_and_keep_their_state_dict_keys():
    net = mlp([10, 8, 8, 4], batch_norm=False)
    assert _kinds(net) == ["Linear", "ReLU", "Linear", "ReLU", "Linear"]
    # the keys BC bundles store and the runtime's head reads
    assert list(net.state_dict()) == ["0.weight", "0.bias", "2.weight", "2.bias", "4.weight", "4.bias"]
    assert mlp([10, 4], batch_norm=False)(torch.zeros(2, 10)).shape == (2, 4)
    assert isinstance(mlp([10, 4], batch_norm=False)[0], nn.Linear)


def test_bad_widths_are_refused():
    with pytest.raises(ValueError, match="at least \\[in, out\\] positive widths"):
        mlp([8])
    with pytest.raises(ValueError, match="positive"):
        mlp([8, 0, 4])
