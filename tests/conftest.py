"""Shared test settings."""

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def single_torch_thread():
    """Runs every test module on one torch thread.

    The test tensors are tiny, so intra-op threads gain nothing, while on a shared 2-core machine
    a descheduled OpenMP thread stalls its partner: the suite ran 10x slower on two threads.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
