# A lawnmower survey: three 380 m legs 80 m apart, two obstacles on each leg's line; fly it with
# guidance=los to rejoin each leg after avoiding. The track is the scenario's own; any scenario config takes
# one with `waypoints: [[x, y, z], ...]` (metres), flown between its start and goal.
# A name of fnn_torch.sim.scenarios.SCENARIOS, the same as the CLIs' --scenario.
# Keywords (override with +scenario.params.<key>=<value>): disturbed=false
name: survey
