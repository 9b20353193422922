# One tall cylinder of radius 20 m, its axis offset_m to the left of the track.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): offset_m=0.0, radius_m=20.0
name: single
