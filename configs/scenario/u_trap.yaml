# A U open towards the start, the goal behind it: a local minimum for potential fields.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
name: u_trap
