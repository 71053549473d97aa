# Cases 3.1 and 3.2 (Tables 3.1, 3.3) with the parameter jumps drawn: 1 to 3 jumps at times
# uniform in [2, 18] s, each to a value uniform in the parameter box. MMTLA (gradient second
# level) against the thesis's fixed-model switching baseline (Cezayirli et al.).
name: siso_jumps
title: "Cases 3.1 and 3.2 with drawn jump times and values"
seed: 3132
runs: 16
batch_size: 2
base: [case_3_1, case_3_2]
horizon: 20.0
schemes: [mmtla, cezayirli]
compare: mmtla
jumps:
  count: [1, 3]
  t: [2.0, 18.0]
  value: {draw: box}
