# Model placement (Section 3.4) on case 3.2's robot arm (p = 2): MMTLA's initial models as a
# random list, a grid, a scrambled Sobol set (N = 2, 8, 64 each) or the enclosing simplex
# (N = p + 1), the true theta and one jump drawn in the box; against the 24 fixed models with
# switching. A short horizon and three N: the bank's cost grows with N (64 models cost about
# 13 times 4 in this loop).
name: placement
title: "Placement: N = 2, 8, 64 as list / grid / qmc, and the simplex, on case 3.2"
seed: 3443
runs: 8
batch_size: 1
base: case_3_2
horizon: 3.0
schemes: [mmtla, cezayirli]
compare: mmtla
theta: {draw: box}
jumps:
  count: 1
  t: [0.5, 2.5]
  value: {draw: box}
placement:
  type: [list, grid, qmc, simplex]
  n: [2, 8, 64]
  schemes: [mmtla]
