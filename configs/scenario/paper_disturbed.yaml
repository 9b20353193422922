# The paper's scenario (horizontal) with 1 m sonar noise, 10 % dropouts and a 0.3 m/s current across the track.
name: paper
params:
  plane: horizontal
disturbance:
  noise_std_m: 1.0
  dropout_prob: 0.1
  current_mps: [0.0, 0.3, 0.0]
