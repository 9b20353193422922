# Reward-filtered imitation: fly perturbations of the current networks, keep per world the best flight that
# did not collide, refit the networks to its commands with fit (configs/optim), iterate.
defaults:
  - cmaes
  - _self_

method: filtered
generations: 10
sigma0: 0.3
