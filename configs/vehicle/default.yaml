# The paper's vehicle: speed 0-4 m/s, |H|, |P| <= 10 deg per second, |pitch| <= 30 deg, length 3 m.
max_speed_mps: 4.0
min_speed_mps: 0.0
max_accel_mps2: 0.5
max_heading_rate_dps: 10.0
max_pitch_rate_dps: 10.0
max_pitch_deg: 30.0
length_m: 3.0
radius_m: 1.0
dt_s: 1.0
