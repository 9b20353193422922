# A U open towards the start, the goal behind it: a local minimum for potential fields.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): width_m=100, depth_m=80, offset_m=0
name: u_trap
