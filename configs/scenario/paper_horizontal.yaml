# The paper's Section 4 box (100 m x 300 m x 50 m) between start and goal, horizontal plane of motion.
name: paper
params:
  plane: horizontal
