# The same drawn jump schedules as siso_jumps (same seed, cases, times and values), with
# jump-aware MMTLA over the least-squares second level and the recovery window
# (docs/jump_aware.md: detector, re-seeding, pruning, the window) as the compared scheme,
# against that row without the window, jump-aware MMTLA over the gradient level, the
# switching baseline (Cezayirli et al.) and thesis-exact MMTLA.
name: siso_jumps_aware
title: "Cases 3.1 and 3.2 with drawn jumps: jump-aware MMTLA"
seed: 3132
runs: 16
batch_size: 2
base: [case_3_1, case_3_2]
horizon: 20.0
schemes: [mmtla_ls_jump_window, mmtla_ls_jump, mmtla_jump, cezayirli, mmtla]
compare: mmtla_ls_jump_window
jumps:
  count: [1, 3]
  t: [2.0, 18.0]
  value: {draw: box}
