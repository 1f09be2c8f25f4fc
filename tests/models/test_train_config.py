import pytest
import torch

from holodex_cli.errors import UsageError
from holodex_cli.models.train_config import (TrainConfig, fingerprint, parse_index_list,
                                             resolve_precision, split_episodes)


def test_episode_split_defaults_and_lists():
    assert split_episodes(list(range(10)), None, None) == (list(range(8)), [8, 9])
    assert split_episodes([0, 1], None, None) == ([0], [1])
    assert split_episodes([0], None, None) == ([0], [])
    assert split_episodes(list(range(5)), [3, 1, 1], None) == ([3, 1], [0, 2, 4])
    assert split_episodes(list(range(5)), None, [0]) == ([1, 2, 3, 4], [0])
    assert split_episodes(list(range(5)), None, []) == ([0, 1, 2, 3, 4], [])
    assert parse_index_list("0-3,7") == [0, 1, 2, 3, 7]
    assert parse_index_list("none") == [] and parse_index_list(None) is None


def test_bad_episode_list():
    with pytest.raises(UsageError, match="`episodes` '3-1': expected numbers"):
        parse_index_list("3-1")


def test_precision_resolution_on_the_cpu():
    cpu = torch.device("cpu")
    assert resolve_precision("auto", cpu) in ("bf16", "fp32")
    assert resolve_precision("fp32", cpu) == "fp32"
    with pytest.raises(UsageError, match="fp16 needs a GPU"):
        resolve_precision("fp16", cpu)


def test_fingerprint_ignores_fields_that_do_not_change_the_result():
    a = TrainConfig(dataset="d", out="a", checkpoint_every=10)
    b = TrainConfig(dataset="d", out="b", checkpoint_every=99, resume=True, num_threads=1)
    assert fingerprint(a) == fingerprint(b)
    assert fingerprint(a) != fingerprint(TrainConfig(dataset="d", out="a", lr=0.1))


@pytest.mark.parametrize("changes, message", [
    (dict(optimizer="rmsprop"), "unknown optimizer 'rmsprop'; choose one of adam, sgd, lars"),
    (dict(epochs=2, steps=10), "give either `epochs` or `steps`, not both"),
    (dict(steps=0), "^`steps` must be > 0, got 0$"),
    (dict(epochs=-1), "^`epochs` must be > 0, got -1$"),
    (dict(batch_size=1), "^`batch_size` must be >= 2 \\(batch statistics\\), got 1$"),
    (dict(lr=0.0), "^`lr` must be > 0, got 0.0$"),
    (dict(augment="zoom"), "^unknown augmentation preset 'zoom'; choose one of holodex, vinn, vinn-shuffle, none$"),
    (dict(input_stage="hsv"), "^unknown input stage 'hsv'; choose one of rgb, standardize, gray$"),
])
def test_train_config_validates_itself_by_field(changes, message):
    with pytest.raises(UsageError, match=message):
        TrainConfig(dataset="d", out="o", **changes).validate()
    cfg = TrainConfig(dataset="d", out="o")
    assert cfg.validate() is cfg
