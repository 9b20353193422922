# The vehicle. The speed range 0-4 m/s is the paper's (Section 4); every other value is this project's
# assumption, since the paper gives none (README: "Where each value comes from").
max_speed_mps: 4.0
min_speed_mps: 0.0
max_accel_mps2: 0.5
brake_mps2: null       # the deceleration it can count on (the plant and the stop envelope); null: max_accel_mps2
min_steerage_mps: 0.0  # below this speed no turn and no pitch (a fin-steered vehicle); 0: it turns at rest
max_heading_rate_dps: 10.0
max_pitch_rate_dps: 10.0
max_pitch_deg: 30.0
length_m: 3.0
radius_m: 1.0
dt_s: 1.0
min_altitude_m: 3.0
stop_envelope: true    # V never above what stops the vehicle stop_margin_m short of the nearest echo in its path
stop_margin_m: 3.0
stop_beams: path       # the echoes it reads: path (S1, S2 within stop_width_m, S4, S5 within stop_height_m of the line of travel), all five, or forward (S3)
stop_width_m: 2.0      # the path's half-width (S1, S2): the vehicle's 1 m radius and 1 m to spare
stop_height_m: 4.5     # its half-height (S4, S5): at the pitch limit an edge between S3 and S4/S5 is unseen
