import faiss
import pytest
import torch


@pytest.fixture(autouse=True)
def _restore_thread_counts():
    """Policy.load sets torch/FAISS threads process-wide (1 by default); keep other tests unaffected."""
    torch_threads, faiss_threads = torch.get_num_threads(), faiss.omp_get_max_threads()
    yield
    torch.set_num_threads(torch_threads)
    faiss.omp_set_num_threads(faiss_threads)
