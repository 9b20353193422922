# The closed-loop stage (fnn_torch.training.closed_loop): CMA-ES (diagonal) over every c, sigma and w of the
# three networks, each generation's population flown in fresh typical worlds with faults drawn per flight.
method: cmaes
generations: 30
popsize: 16
sigma0: 0.5            # initial step in units of the scales below
worlds_per_kind: 2     # fresh worlds of each of the 8 typical kinds per generation (one flight each)
clutter_per_generation: 2  # fresh clutter fields per generation (seeds far from the suite's and validation's)
passages_per_generation: 2 # fresh narrowing corridors and walls with a gap, exits and widths of their own
traps_per_generation: 0 # fresh passages closed at their far end (dead ends, U-traps), 40-110 m wide, 60-150 m long
climbs_per_generation: 1 # fresh tall obstacles on the track in the vertical plane: spheres of 18-30 m, boxes topping 8-20 m above
families:              # every other world family (sim.families) -> fresh worlds of it per generation; 0: not trained on
  overhang: 0          # (validation flies every family all the same: val_every_family)
  ceiling: 0
  ledge: 0
  arch: 0
  canyon: 0
  slope: 0
  pillars: 0
  under_ice: 0
  pair: 0
hold_out: []           # families left out of training and validation (bench.generalise --leave-out holds out each in turn)
replay_per_generation: 4 # worlds of earlier generations where the estimate or a candidate collided or missed a goal the start reached, flown again
replay_times: 3        # each at most this many times (while some flight of the search still fails in it)
episode_time_s: 160.0
anchor: 0.02           # score penalty: anchor * mean squared scaled deviation from the start
exact_open_water: true # in open water (all sonars at D) every candidate commands exactly what the expert rules do: their target-angle MFs, w projected
mirror: false          # left-right mirror equivariance of what is learned: S1 and S2 share MFs, mirrored rules one consequent change (H negated)
mirror_vertical: false # the same up-down: S4 and S5 share MFs, T_V mirrored, P negated
pursuit: 0.0           # instead (exact_open_water: false): score penalty pursuit * the largest |command - the expert rules'| / limits in open water; 0: off
val_every: 5           # generations between flights of the estimate on the validation set
val_draws: 3           # the validation flights as they are, then val_draws - 1 times with faults drawn as in training
val_repeats: 1         # the validation scenarios flown this many times as they are (own noise draws each)
val_worlds_per_kind: 4 # held-out worlds of every training kind (and clutter) added to the validation set
val_every_family: false # true: ... and of every other world family (sim.families) not held out, trained on or not
per_family: true       # keep an estimate only if in every kind of validation world it collides no more often than the start and loses no goals beyond the noise
safety_percentile: 0   # > 0: keep only estimates no closer to obstacles than the start at this percentile of flights
average_last: 0        # > 1: the mean of the last this many safe validated estimates is a candidate too
refit_epochs: 5        # used by method=filtered only
background: true       # fly the validation flights in a second process, beside the generations (same results)
scale_c_distance: 0.1  # u units (1 = S_c): one step moves a distance MF centre by 0.1
scale_c_angle_deg: 5.0
scale_log_sigma: 0.15
scale_w_deg: 1.0
scale_w_mps: 0.25
seed: ${seed}            # the run's seed (python train.py seed=1 changes the worlds, draws and search)
objective:             # per flight, higher is better (README: "The closed-loop objective")
  goal: 1.0
  collision: 10.0      # must exceed the sum of the others: a collision scores below any safe flight
  time: 0.5
  clearance: 2.0      # closest approach below margin_m
  margin_m: 8.0
  effort: 0.05
  progress: 1.0
faults:                # each kind present with probability prob, its level uniform up to the maximum
  prob: 0.5
  noise_max_m: 2.0
  dropout_max: 0.3
  spurious_max: 0.05
  current_max_mps: 0.5
  latency_prob: 0.25
  noise_without_echo: true  # the noise moves beams without an echo too (the simulator's sonar: echoes only)
