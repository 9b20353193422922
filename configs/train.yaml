# python train.py [group=option ...] [key=value ...]
# The main job: typical-environment data -> the three fuzzy networks trained (+ DAgger) -> closed-loop
# evaluation next to the baselines, everything in a new run directory under runs/.
defaults:
  - train_schema
  - _self_
  - vehicle: kinematic
  - sonar: default
  - net: default
  - rule_base: expert
  - optim: hybrid
  - closed_loop: cmaes
  - data: typical
  - scenario: suite
  - guidance: point
  - hydra: default
  - experiment: null
  - sweep: null

seed: 0
networks: [heading, pitch, speed]
evaluate: true
select_closed_loop: true
sonar_hold: 2  # periods a lost echo is held when the networks fly (fnn_torch.runtime.SonarHold); 0 = off
trap_escape: true  # the evaluation flies the controllers behind fnn_torch.runtime.TrapEscape (false: without)
plots: true
resume: null
