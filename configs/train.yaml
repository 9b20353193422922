# python train.py [group=option ...] [key=value ...]
# Until the training issue lands, the main job flies the reference controllers through the simulator.
defaults:
  - train_schema
  - _self_
  - vehicle: default
  - sonar: default
  - scenario: paper_horizontal
  - hydra: default
  - experiment: null

seed: 0
plots: true
