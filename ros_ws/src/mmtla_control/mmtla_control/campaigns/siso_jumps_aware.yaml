# The same drawn jump schedules as siso_jumps (same seed, cases, times and values), with
# jump-aware MMTLA over the least-squares second level and the recovery window at the
# start and after each detection (docs/jump_aware.md: detector, re-seeding, pruning, the
# window) as the compared scheme, against the switching baseline (Cezayirli et al.) with
# the same start-up window and without it, that row with the window after detections
# only and without any, jump-aware MMTLA over the gradient level and thesis-exact MMTLA.
name: siso_jumps_aware
title: "Cases 3.1 and 3.2 with drawn jumps: jump-aware MMTLA"
seed: 3132
runs: 16
batch_size: 2
base: [case_3_1, case_3_2]
horizon: 20.0
schemes: [mmtla_ls_jump_window_start, cezayirli_start, cezayirli, mmtla_ls_jump_window,
          mmtla_ls_jump, mmtla_jump, mmtla]
compare: mmtla_ls_jump_window_start
jumps:
  count: [1, 3]
  t: [2.0, 18.0]
  value: {draw: box}
