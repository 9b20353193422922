# @package _global_
# python train.py experiment=smoke
# A short run: tiny data, three epochs, no DAgger, two small closed-loop generations, evaluated on the
# paper scenario only.
defaults:
  - override /data: tiny
  - override /scenario: paper_horizontal

optim:
  epochs: 3
select_closed_loop: false
closed_loop:  # two small generations, judged on the validation set and one held-out world per kind, calm
  generations: 2
  popsize: 4
  worlds_per_kind: 1
  clutter_per_generation: 1
  passages_per_generation: 1
  val_every: 2
  val_draws: 1
  val_worlds_per_kind: 1
