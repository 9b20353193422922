"""The learning benchmark's flight list: calm scenarios once, disturbed ones once per draw."""

from __future__ import annotations

import pytest

from fnn_torch.bench.learning import with_draws
from fnn_torch.sim.scenarios import validation_set


def test_with_draws_flies_each_disturbed_scenario_once_per_draw():
    scenarios = validation_set()
    calm = [s for s in scenarios if not s.disturbed]
    flights = with_draws(scenarios, 3)
    assert len(flights) == len(calm) + 3 * (len(scenarios) - len(calm))
    assert [s.name for s in flights[:len(calm)]] == [s.name for s in calm]
    for s in scenarios:
        assert sum(f is s for f in flights) == (3 if s.disturbed else 1), s.name
    assert with_draws(scenarios, 1) == calm + [s for s in scenarios if s.disturbed]


@pytest.mark.parametrize("draws", [0, -1, 1.5, True, None, "3"])
def test_with_draws_refuses_a_count_that_is_not_a_positive_integer(draws):
    with pytest.raises(ValueError, match="draws must be an integer >= 1"):
        with_draws(validation_set(), draws)
