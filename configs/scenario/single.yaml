# One tall cylinder of radius 20 m, its axis offset_m to the left of the track.
name: single
params:
  offset_m: 0.0
  radius_m: 20.0
