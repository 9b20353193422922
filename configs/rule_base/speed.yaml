# Expert rules of the speed network V(S1..S5): 3^5 = 243 rules. V in m/s: the paper's five levels.
# The first rule that matches decides; an input left out matches every label.
inputs:
  S1: [I, O, D]
  S2: [I, O, D]
  S3: [I, O, D]
  S4: [I, O, D]
  S5: [I, O, D]
output: V
levels: {FB: 4.0, FS: 3.0, LB: 2.0, LS: 1.0, ZO: 0.0}
rules:
  - S1 is I and S2 is I and S3 is I and S4 is I and S5 is I -> ZO
  - S3 is I -> LS
  - S1 is I -> LB
  - S2 is I -> LB
  - S4 is I -> LB
  - S5 is I -> LB
  - S3 is O -> FS
  - always -> FB
