# Helicopter model following (Table 6.2) with the physical constants of Table 6.1 (gravity
# excepted) each drawn uniform in +-10 % of the nominal, at both fidelity levels, over the
# first 30 s (the square waves' first switch at 25 s). MMTLA (models 6.21) against the single
# adaptive model.
name: heli_theta
title: "Helicopter: true theta drawn around the nominal, thesis and lab fidelity"
seed: 6162
runs: 10
batch_size: 1
base: heli_square
horizon: 30.0
schemes: [mmtla, single]
compare: mmtla
fidelity: [thesis, lab]
theta: {draw: nominal, pm_percent: 10.0}
