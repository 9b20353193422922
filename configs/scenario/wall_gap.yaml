# A wall with a 30 m gap centred 20 m left of the track.
name: wall_gap
params:
  gap_centre_m: 20.0
  gap_width_m: 30.0
