# @package _global_
# python train.py -m sweep=optuna [hydra.sweeper.n_trials=20]
# Optuna (TPE) maximises the closed-loop validation score (result.json's objective) over eta_c, eta_sigma and
# the ridge of the default hybrid learning (which solves w by least squares, so eta_w has no effect there;
# with optim=adam search optim.lr_w too).
defaults:
  - override /hydra/sweeper: optuna

hydra:
  sweeper:
    direction: maximize
    study_name: fnn_lr
    n_trials: 12
    n_jobs: 1
    sampler:
      seed: 0
    params:
      optim.ridge: tag(log, interval(0.00001, 0.1))
      optim.lr_c: tag(log, interval(0.0001, 0.01))
      optim.lr_sigma: tag(log, interval(0.0001, 0.01))
  hydra_logging:
    loggers:
      alembic:  # optuna's storage layer announces its plugins at INFO: not this sweep's story
        level: WARNING
