# The expert rules with a more careful speed network: slow as soon as anything is in sonar range.
# python train.py rule_base=cautious
defaults:
  - expert
  - _self_

speed:
  rules:
    - S1 is I and S2 is I and S3 is I and S4 is I and S5 is I -> ZO
    - S3 is I -> LS
    - S1 is I -> LS
    - S2 is I -> LS
    - S4 is I -> LB
    - S5 is I -> LB
    - S3 is O -> LB
    - S1 is O -> FS
    - S2 is O -> FS
    - always -> FB
