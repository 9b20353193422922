# @package _global_
# python train.py experiment=suite_disturbed
# The whole suite with noisy sonars everywhere.
defaults:
  - override /scenario: suite
  - override /sonar: noisy
