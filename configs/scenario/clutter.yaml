# Seeded random cylinders, spheres and boxes, one on the track; one scenario per seed.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): seeds=[0,1,2,3,4,5,6,7], n_obstacles=10
name: clutter
