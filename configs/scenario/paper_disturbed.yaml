# The paper's scenario (horizontal) with 1 m sonar noise, 10 % dropouts and a 0.3 m/s current across the track.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): plane=horizontal
name: paper_disturbed
