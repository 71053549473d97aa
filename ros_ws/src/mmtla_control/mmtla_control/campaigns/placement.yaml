# Model placement (Section 3.4) on case 3.2's robot arm (p = 2): MMTLA's initial models as a
# random list, a grid, a scrambled Sobol set (N = 2 to 64 each) or the enclosing simplex
# (N = p + 1), the true theta and one jump drawn in the box; against the 24 fixed models with
# switching. A short horizon: the bank's cost grows with N.
name: placement
title: "Placement: N from 2 to 64, list / grid / qmc / simplex, on case 3.2"
seed: 3443
runs: 3
batch_size: 1
base: case_3_2
horizon: 4.0
schemes: [mmtla, cezayirli]
compare: mmtla
theta: {draw: box}
jumps:
  count: 1
  t: [1.0, 3.0]
  value: {draw: box}
placement:
  type: [list, grid, qmc, simplex]
  n: [2, 4, 8, 16, 32, 64]
  schemes: [mmtla]
