# A passage open towards the start and closed at its end, the goal behind it (one of the edge scenarios).
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): width_m=50, length_m=150, offset_m=0
name: dead_end
