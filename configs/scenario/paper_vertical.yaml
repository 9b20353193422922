# The paper's Section 4 box (100 m x 300 m x 50 m) between start and goal, vertical plane of motion.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): plane=vertical
name: paper_vertical
