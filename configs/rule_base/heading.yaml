# Expert rules of the heading network H(S1, S2, S3, T_H): the paper's 3 x 3 x 3 x 7 = 189-rule grid.
# Distances: I inside the limit distance S_c(V), O outside S_c but inside the sonar range, D no echo.
# T_H: positive = goal to the left. H: positive = turn left, degrees per control period.
# The first rule that matches decides; an input left out matches every label.
inputs:
  S1: [I, O, D]
  S2: [I, O, D]
  S3: [I, O, D]
  T_H: [NB, NM, NS, ZO, PS, PM, PB]
output: H
levels: {TLL: 10.0, TL: 5.0, TF: 0.0, TR: -5.0, TRR: -10.0}
rules:
  # danger ahead: turn hard towards the open side, else towards the goal, else left
  - S3 is I and S1 is I and S2 is I -> TLL
  - S3 is I and S2 is I -> TLL
  - S3 is I and S1 is I -> TRR
  - S3 is I and S1 is D and S2 is O -> TLL
  - S3 is I and S2 is D and S1 is O -> TRR
  - S3 is I and T_H is NB|NM|NS -> TRR
  - S3 is I -> TLL
  # close on one side only: veer away from it
  - S1 is I and S2 is I -> TF
  - S1 is I -> TR
  - S2 is I -> TL
  # obstacle ahead beyond S_c: begin avoiding, towards the open side or the goal's side
  - S3 is O and S1 is O and S2 is O and T_H is NB|NM|NS -> TR
  - S3 is O and S1 is O and S2 is O -> TL
  - S3 is O and S1 is D and S2 is D and T_H is NB|NM|NS -> TR
  - S3 is O and S1 is D and S2 is D -> TL
  - S3 is O and S1 is D -> TL
  - S3 is O and S2 is D -> TR
  # an obstacle on the goal's side: hold the course rather than turn into it
  - S1 is O and T_H is PS|PM|PB -> TF
  - S2 is O and T_H is NB|NM|NS -> TF
  # open water: turn towards the goal
  - T_H is NB|NM -> TRR
  - T_H is NS -> TR
  - T_H is ZO -> TF
  - T_H is PS -> TL
  - T_H is PM|PB -> TLL
