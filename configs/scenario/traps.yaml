# Traps that no other set holds (fnn_torch.sim.scenarios.trap_set): U-traps and dead ends of other sizes,
# off the track to either side, each calm and in three currents across the track (0.2, -0.3, 0.4 m/s) with
# the standard sonar faults; 64 flights, to try a trap escape on what it was not tuned on.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
name: traps
