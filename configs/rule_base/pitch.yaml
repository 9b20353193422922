# Expert rules of the pitch network P(S3, S4, S5, T_V): 3 x 3 x 3 x 7 = 189 rules.
# S4 looks forward-up, S5 forward-down. T_V: positive = goal above the nose. P: positive = nose up, degrees
# per control period. The first rule that matches decides; an input left out matches every label.
inputs:
  S3: [I, O, D]
  S4: [I, O, D]
  S5: [I, O, D]
  T_V: [NB, NM, NS, ZO, PS, PM, PB]
output: P
levels: {TTU: 10.0, TU: 5.0, TZO: 0.0, TD: -5.0, TDD: -10.0}
rules:
  # danger ahead: pitch hard towards the open side, else towards the goal, else up
  - S3 is I and S4 is I and S5 is I -> TTU
  - S3 is I and S5 is I -> TTU
  - S3 is I and S4 is I -> TDD
  - S3 is I and S4 is D and S5 is O -> TTU
  - S3 is I and S5 is D and S4 is O -> TDD
  - S3 is I and T_V is NB|NM|NS -> TDD
  - S3 is I -> TTU
  # close above or below only: move away from it
  - S4 is I and S5 is I -> TZO
  - S5 is I -> TU
  - S4 is I -> TD
  # obstacle ahead beyond S_c: begin avoiding, towards the open side or the goal's side
  - S3 is O and S4 is O and S5 is O and T_V is NB|NM|NS -> TD
  - S3 is O and S4 is O and S5 is O -> TU
  - S3 is O and S4 is D and S5 is D and T_V is NB|NM|NS -> TD
  - S3 is O and S4 is D and S5 is D -> TU
  - S3 is O and S4 is D -> TU
  - S3 is O and S5 is D -> TD
  # an obstacle on the goal's side: hold the pitch rather than steer into it
  - S4 is O and T_V is PS|PM|PB -> TZO
  - S5 is O and T_V is NB|NM|NS -> TZO
  # open water: pitch towards the goal
  - T_V is NB|NM -> TDD
  - T_V is NS -> TD
  - T_V is ZO -> TZO
  - T_V is PS -> TU
  - T_V is PM|PB -> TTU
