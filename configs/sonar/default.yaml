# The sonar. Range D = 50 m is the paper's (Section 4); the side-beam angle theta = 30 deg is assumed (the
# paper names theta in eq. 1 but gives no value); one ray per beam, no faults.
range_m: 50.0
side_angle_deg: 30.0
cone_half_angle_deg: 0.0
cone_rays: 1
noise_std_m: 0.0
# true: the noise also moves a beam without an echo (open water reads D + noise, clipped to D);
# false: the noise moves echoes only, as a sonar that reports no return as no return
noise_without_echo: true
dropout_prob: 0.0
spurious_prob: 0.0
spurious_max_m: 20.0
altimeter_range_m: 100.0
