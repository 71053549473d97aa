# TRMS step (Tables 5.2/5.3) with the rig's physical constants (Table 5.1) each drawn
# uniform in +-10 % of the nominal, so the true theta (5.52) moves around the nominal, at
# both fidelity levels. MMTLA (the four models of 5.53) against the single adaptive model.
name: trms_theta
title: "TRMS step: true theta drawn around the nominal, thesis and lab fidelity"
seed: 5152
runs: 25
batch_size: 1
base: trms_step
horizon: 20.0
schemes: [mmtla, single]
compare: mmtla
fidelity: [thesis, lab]
theta: {draw: nominal, pm_percent: 10.0}
