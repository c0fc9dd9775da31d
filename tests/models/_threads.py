"""One intra-op thread for the detector tests.

On the shared two-core CI machines, two OpenMP threads per process contend with the other
processes and spin-wait: a small detector training step measured 23 s with two threads and
2.3 s with one. Import ``single_thread`` into a test module to apply it there.
"""
import pytest
import torch


@pytest.fixture(autouse=True, scope='module')
def single_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
