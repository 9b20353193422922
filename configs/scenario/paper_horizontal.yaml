# The paper's Section 4 box (100 m x 300 m x 50 m) between start and goal, horizontal plane of motion.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): plane=horizontal
name: paper_horizontal
