# A sphere of radius 25 m on the track, passed over or under (vertical plane of motion).
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): plane=vertical
name: sphere
