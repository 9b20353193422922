# Seeded random cylinders, spheres and boxes, one on the track; one scenario per seed.
name: clutter
params:
  seeds: [0, 1, 2, 3, 4, 5, 6, 7]
  n_obstacles: 10
