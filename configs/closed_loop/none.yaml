# No closed-loop stage: the run ships the best of the expert rules and the imitation rounds.
defaults:
  - cmaes
  - _self_

method: none
