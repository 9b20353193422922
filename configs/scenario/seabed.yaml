# A seabed at 150 m rising to a ridge whose crest (peak_z_m) stands above the cruise depth of 200 m.
name: seabed
params:
  plane: vertical
  peak_z_m: 215.0
