# Open water: nothing between start and goal.
name: open
params:
  plane: horizontal
