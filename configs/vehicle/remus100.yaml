# A REMUS 100 (python train.py vehicle=remus100): Prestero's (2001) 6-DOF model of the hull, flown through
# heading, pitch and speed autopilots (fnn_torch.sim.remus; its parameters: fnn_torch.hull.Remus100, set
# with hull.<name>=...). The speed range, the turn and pitch rates, the pitch limit and the deceleration are
# measured from the model when the job is built (fnn_torch.sim.remus.measured_limits), never typed here.
# The rule bases and the generated worlds are written for the paper's 4 m/s vehicle: on this one a rule
# base's output levels are scaled into its limits (config.fitted_levels: FB = 4 m/s becomes its top speed)
# and the generated worlds' time limits (data and closed_loop episode_time_s, as set) by 4 m/s over its
# top speed (config.slowness).
dynamics: remus100
length_m: 1.33         # l in eq. (7): the hull's length
radius_m: 1.0          # the collision sphere of the kinematic vehicle, so the two vehicles' tables compare
dt_s: 1.0
min_altitude_m: 3.0
stop_envelope: true
stop_margin_m: 3.0
stop_beams: path
stop_width_m: 2.0
stop_height_m: 4.5
hull: {}               # overrides of fnn_torch.hull.Remus100, e.g. hull.fin_max_deg=20
