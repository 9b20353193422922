# A wall with a 30 m gap centred 20 m left of the track.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): gap_centre_m=20.0, gap_width_m=30.0
name: wall_gap
