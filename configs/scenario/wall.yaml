# A 200 m wide, 10 m thick wall square across the track.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
name: wall
