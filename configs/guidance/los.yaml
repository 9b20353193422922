# Line-of-sight track guidance (beyond the paper): T_H and T_V aim lookahead_m ahead along the track's
# current segment, so the vehicle rejoins its line and depth after avoiding. fnn_torch.track.Guidance.
name: los
lookahead_m: 40.0   # the aim point's distance ahead along the line; within the 50 m sonar range
acceptance_m: 10.0  # a waypoint counts as passed this far before the end of its segment, along it
