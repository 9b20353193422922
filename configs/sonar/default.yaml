# The sonar. Range D = 50 m is the paper's (Section 4); the side-beam angle theta = 30 deg is assumed (the
# paper names theta in eq. 1 but gives no value); one ray per beam, no faults.
range_m: 50.0
side_angle_deg: 30.0
cone_half_angle_deg: 0.0
cone_rays: 1
noise_std_m: 0.0
# false: the noise moves echoes only; a beam without a return reads D, as a sonar reports no return.
# true: it moves every reading, so open water reads D + noise, clipped to D (phantom echoes inside the range)
noise_without_echo: false
dropout_prob: 0.0
spurious_prob: 0.0
spurious_max_m: 20.0
altimeter_range_m: 100.0
