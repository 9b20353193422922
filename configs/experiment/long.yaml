# @package _global_
# python train.py experiment=long
# A longer closed-loop stage (about nine times the default budget) for the score-against-budget picture:
# closed_loop.png in the run directory.
closed_loop:
  generations: 200
  worlds_per_kind: 3
  val_every: 20
