# The evaluation suite: paper (3 planes), single obstacles at offsets, sphere, wall, wall with a gap,
# narrowing corridor, U-trap, seabed ridge (vertical, free), seeded clutter; each also disturbed.
name: suite
params:
  clutter_seeds: 8
  disturbed: true
  include_paper: true
