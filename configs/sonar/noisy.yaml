# Sonar faults everywhere: 1 m Gaussian noise, 10 % dropouts (read D), 2 % spurious short echoes.
defaults:
  - default
  - _self_
noise_std_m: 1.0
dropout_prob: 0.1
spurious_prob: 0.02
