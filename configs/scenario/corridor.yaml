# A funnel narrowing to a 30 m exit centred 25 m left of the track.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
name: corridor
