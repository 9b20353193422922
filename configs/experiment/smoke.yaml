# @package _global_
# python train.py experiment=smoke
# A run of a few seconds: tiny data, three epochs, no DAgger, evaluated on the paper scenario only.
defaults:
  - override /data: tiny
  - override /scenario: paper_horizontal

optim:
  epochs: 3
select_closed_loop: false
closed_loop:
  generations: 2
  popsize: 4
  worlds_per_kind: 1
  val_every: 1
