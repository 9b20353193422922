# Scenarios like the suite's but not in it (model selection; see scenarios.validation_set).
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): clutter_seeds=6
name: validation
