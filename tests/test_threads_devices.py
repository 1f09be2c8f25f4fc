"""The one thread setter (torch + FAISS) and the one torch device resolver."""

import os

import faiss
import pytest
import torch

from holodex_cli.errors import UsageError
from holodex_cli.models.device import resolve_device
from holodex_cli.threads import set_threads
from tests.thread_counts import _restore_thread_counts  # noqa: F401 (autouse fixture)


def test_set_threads_gives_torch_and_faiss_the_same_count():
    set_threads(1)
    assert torch.get_num_threads() == 1 and faiss.omp_get_max_threads() == 1
    torch.set_num_threads(2)
    set_threads(None)  # torch keeps its count, FAISS follows it
    assert torch.get_num_threads() == 2 and faiss.omp_get_max_threads() == 2


def test_set_threads_shares_the_cpus_between_processes():
    set_threads(None, processes=2)
    share = max(1, (os.cpu_count() or 1) // 2)
    assert torch.get_num_threads() == share and faiss.omp_get_max_threads() == share
    set_threads(1, processes=4)  # an explicit count wins
    assert torch.get_num_threads() == 1


def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type in ("cpu", "cuda", "mps")
    for bad in ("gpu", "", "meta"):
        with pytest.raises(UsageError, match="unknown device"):
            resolve_device(bad)
    if not torch.cuda.is_available():
        for name in ("cuda", "cuda:1"):
            with pytest.raises(UsageError, match="no CUDA device"):
                resolve_device(name)


def test_capped_holds_every_stage_to_the_jobs_share_and_restores_the_counts():
    from holodex_cli.threads import capped

    set_threads(2)
    with capped(1):
        assert (torch.get_num_threads(), faiss.omp_get_max_threads()) == (1, 1)
        set_threads(None, processes=1)  # the trainer's "every core": the job's one
        assert torch.get_num_threads() == 1
        set_threads(8)
        assert (torch.get_num_threads(), faiss.omp_get_max_threads()) == (1, 1)
    assert (torch.get_num_threads(), faiss.omp_get_max_threads()) == (2, 2)
