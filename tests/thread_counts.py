"""Policy.load sets torch/FAISS thread counts process-wide; tests restore them afterwards."""

import faiss
import pytest
import torch


@pytest.fixture(autouse=True)
def _restore_thread_counts():
    torch_threads, faiss_threads = torch.get_num_threads(), faiss.omp_get_max_threads()
    yield
    torch.set_num_threads(torch_threads)
    faiss.omp_set_num_threads(faiss_threads)
