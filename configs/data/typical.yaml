# Typical-environment samples labelled by the privileged teacher (fnn_torch.data.typical).
seed: 0
worlds_per_kind: 5
vehicles_per_world: 32
episode_time_s: 70.0
explore_prob: 0.3
explore_deg: 5.0
noise_std_m: 0.0
dropout_prob: 0.0
kinds: [open, ahead, side, wall, corner, gap, vertical, seabed]
open_water_fraction: 0.25
dagger_rounds: 0
val_fraction: 0.2
mirror: true
root: data
