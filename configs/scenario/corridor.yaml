# A funnel narrowing to a 30 m exit centred 25 m left of the track.
name: corridor
params:
  n_steps: 6
  exit_centre_m: 25.0
  exit_width_m: 30.0
