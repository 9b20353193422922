# @package _global_
# python train.py -m sweep=optuna [hydra.sweeper.n_trials=20]
# Optuna (TPE) searches the three learning rates for the lowest validation objective.
defaults:
  - override /hydra/sweeper: optuna

hydra:
  sweeper:
    direction: minimize
    study_name: fnn_lr
    n_trials: 12
    n_jobs: 1
    sampler:
      seed: 0
    params:
      optim.lr_w: tag(log, interval(0.001, 0.1))
      optim.lr_c: tag(log, interval(0.0001, 0.01))
      optim.lr_sigma: tag(log, interval(0.0001, 0.01))
