# The edge scenarios: a face too tall to climb, a wide box centred on the track (free plane), a second obstacle
# soon after the first (vertical and horizontal plane), a dead end and the U-trap; each also disturbed.
# Success is not expected in all of them; a collision is a failure in every one.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): disturbed=true
name: edge
