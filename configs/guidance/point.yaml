# The paper's guidance (eq. 2-6): T_H and T_V point at the next waypoint of the scenario's track (the goal
# when it has none). fnn_torch.track.Guidance.
name: point
lookahead_m: 40.0   # unused by point guidance
acceptance_m: 10.0  # a waypoint counts as passed this far before the end of its segment, along it
