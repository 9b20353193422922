"""Shared test settings: hypothesis without an on-disk example database or deadlines (no timing asserts),
and torch on one thread (tiny ops: on a busy 2-core machine, thread hand-offs cost more than the work)."""

import pytest
from hypothesis import settings

settings.register_profile("sim", database=None, deadline=None, max_examples=100)
settings.load_profile("sim")


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)
