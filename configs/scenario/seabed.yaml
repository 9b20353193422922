# A seabed at 150 m rising to a ridge whose crest (peak_z_m) stands above the cruise depth of 200 m.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): plane=vertical, peak_z_m=215.0
name: seabed
