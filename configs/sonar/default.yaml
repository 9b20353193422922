# The paper's sonar: range D = 50 m, side beams at 30 deg, one ray per beam, no faults.
range_m: 50.0
side_angle_deg: 30.0
cone_half_angle_deg: 0.0
cone_rays: 1
noise_std_m: 0.0
dropout_prob: 0.0
spurious_prob: 0.0
spurious_max_m: 20.0
altimeter_range_m: 100.0
