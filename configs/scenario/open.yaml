# Open water: nothing between start and goal.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): plane=horizontal
name: open
