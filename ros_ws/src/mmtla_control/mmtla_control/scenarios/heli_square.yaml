# Thesis Section 6.6: Table 6.2 (elevation and travel).
name: heli_square
table: '6.2'
case: '6.1'
title: '3-DOF helicopter: model following of square-wave driven reference models'
notes: 'Observer A = diag(-1, -2, -1, -2, -1, -2) and the models (6.21) as the thesis gives them; box
  spanned by models 1 and 4; single model at model 1. The thesis gives neither the reference models nor
  the gains: each output follows w^4/(s + w)^4 with w = 1 rad/s driven by the square waves u_M1 (0.3 rad)
  and u_M2 (0.8 rad), period 50 s; the extended loop (relative degree 4) uses poles at -2: c = [16, 32,
  24, 8]. Adaptation gain Gamma = 1 (6.16). The extension starts at the hover thrust the initial estimate
  implies (the thesis models imply 25, 6.7, 3.5 and 1.3 V; the rig needs 3.82 V).'
plant:
  model: heli
  fidelity: thesis
  options: {}
reference:
  elevation: {type: square, amp: 0.3, period: 50.0, omega: 1.0}
  travel: {type: square, amp: 0.8, period: 50.0, omega: 1.0}
horizon: 100.0
control_period: 0.001
seed: 0
metrics: {rate_hz: 1000.0, band: 0.02}
box:
  lower: [-2.5, -3.0, -0.5, 0.1, -0.8, -8.0, -0.8, 1.5, -0.8, -0.8]
  upper: [-0.8, -1.2, 0.0, 0.6, 0.5, -5.2, 0.0, 2.2, 0.0, -0.2]
ekf: {Q: 0.3333333333333333, R: 0.03333333333333333, P0: 1.0, theta: nominal, noise_time: continuous}
common:
  controller:
    gains:
      elevation: [16.0, 32.0, 24.0, 8.0]
      travel: [16.0, 32.0, 24.0, 8.0]
    v_max: 24.0
    z1_min: 0.2
    sigma_min: 0.001
    freeze_when_saturated: true
  observer:
    A: [-1.0, -2.0, -1.0, -2.0, -1.0, -2.0]
  adaptation_gain: 1.0
schemes:
- name: mmtla
  label: MMTLA (4 models of 6.21)
  kind: mmtla
  models:
    type: list
    values:
    - [-2.5, -3.0, -0.5, 0.1, -0.8, -8.0, -0.8, 1.5, -0.8, -0.8]
    - [-2.0, -2.4, -0.3, 0.3, -0.4, -7.0, -0.6, 1.7, -0.5, -0.6]
    - [-1.4, -1.8, -0.1, 0.4, 0.1, -6.0, -0.3, 2.0, -0.2, -0.4]
    - [-0.8, -1.2, 0.0, 0.6, 0.5, -5.2, 0.0, 2.2, 0.0, -0.2]
  weights:
    method: gradient
    gamma: 1000.0
    normalized: true
    eps: 1.0e-06
    w0: [0.25, 0.25, 0.25, 0.25]
- name: single
  label: single adaptive model (model 1)
  kind: single
  models:
    type: list
    values:
    - [-2.5, -3.0, -0.5, 0.1, -0.8, -8.0, -0.8, 1.5, -0.8, -0.8]
- name: mmtla_offset_free
  label: MMTLA offset-free (nominal-hover start, Gamma = 10 I)
  kind: mmtla
  models:
    type: list
    values:
    - [-2.5, -3.0, -0.5, 0.1, -0.8, -8.0, -0.8, 1.5, -0.8, -0.8]
    - [-2.0, -2.4, -0.3, 0.3, -0.4, -7.0, -0.6, 1.7, -0.5, -0.6]
    - [-1.4, -1.8, -0.1, 0.4, 0.1, -6.0, -0.3, 2.0, -0.2, -0.4]
    - [-0.8, -1.2, 0.0, 0.6, 0.5, -5.2, 0.0, 2.2, 0.0, -0.2]
  weights:
    method: gradient
    gamma: 1000.0
    normalized: true
    eps: 1.0e-06
    w0: [0.25, 0.25, 0.25, 0.25]
  # the elevation overshoot is two transients, not an offset (docs/control.md): the
  # extension starts at the nominal model's hover thrust (3.82 V) instead of the initial
  # estimate's (4.79 V), and the first level adapts with Gamma = 10 I instead of I
  offset_free:
    start: nominal
    adaptation_gain: 10.0
thesis:
  single:
    elevation: {mp: 25.56, mu: 13.4, ts: 9.84, ess: 0.0, tv: 104.31, ce: 1424.7, rmse: 0.0195}
    travel: {mp: 9.8, mu: 30.9, ts: 23.0, ess: 0.0, tv: 18.37, ce: 106.7, rmse: 0.1232}
  mmtla:
    elevation: {mp: 0.0, mu: 0.0, ts: 4.64, ess: 0.0, tv: 38.17, ce: 1415.0, rmse: 0.0225}
    travel: {mp: 3.4, mu: 17.78, ts: 15.5, ess: 0.0, tv: 16.47, ce: 83.02, rmse: 0.0576}
