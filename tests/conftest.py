"""Shared test settings: hypothesis reproducible and without an on-disk example database or deadlines (no
timing asserts), and torch on one thread (tiny ops: on a busy 2-core machine, thread hand-offs cost more
than the work).

Hypothesis runs derandomised by default (profile ``ci``: the same examples on every run and machine, so a
failure replays). ``HYPOTHESIS_PROFILE=explore`` draws fresh examples; a failure then prints the seed to
replay it with ``--hypothesis-seed``.
"""

import os

import pytest
from hypothesis import settings

settings.register_profile("ci", database=None, deadline=None, max_examples=100, derandomize=True,
                          print_blob=True)
settings.register_profile("explore", database=None, deadline=None, max_examples=100, print_blob=True)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
settings.load_profile(PROFILE)


def pytest_report_header(config):
    return f"hypothesis profile: {PROFILE} (HYPOTHESIS_PROFILE=explore for fresh examples)"


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)
