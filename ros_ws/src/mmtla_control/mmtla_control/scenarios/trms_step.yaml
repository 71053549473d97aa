# Thesis Section 5.7, case 5.1: Tables 5.2/5.3 (simulation rows).
name: trms_step
table: 5.2/5.3
case: '5.1'
title: 'TRMS step: pitch 0.5 rad, yaw 1 rad'
notes: 'Gains, observer and EKF as the thesis gives them: (5.12) orders c_1i with the highest derivative,
  so c_1i = [30, 45, 60] is s^3 + 30 s^2 + 45 s + 60 (both it and the reversed reading are Hurwitz); here
  gains are listed as [c on e, c on e'', c on e'''']. A = diag(-3, -8, -3) per output, EKF Q = 1/3, R
  = 0.1/3 (spectral densities of A.4), P0 = I, models (5.53) reconstructed as the plant notes say, box
  spanned by models 1 and 4. The thesis''s adaptive law (5.6) has unit gain; with Gamma = I neither scheme
  lifts the pitch to a 0.5 rad step within 30 s (measured), so Gamma = 100 I is used for both schemes.'
plant:
  model: trms
  fidelity: thesis
  options: {cross_sign: thesis}
reference:
  pitch: {type: step, value: 0.5}
  yaw: {type: step, value: 1.0}
horizon: 30.0
control_period: 0.001
seed: 0
metrics: {rate_hz: 1000.0, band: 0.02}
box:
  lower: [-1, -1, 3, -1, -1, -1, -1, -1, 3, 3, -2, -2, -1, -1, -1, -1]
  upper: [3, 3, 8, 2, 3, 2, 2, 3, 8, 8, 1, 1, 3, 3, 3, 3]
ekf: {Q: 0.3333333333333333, R: 0.03333333333333333, P0: 1.0, theta: nominal, noise_time: continuous}
common:
  controller:
    gains:
      pitch: [60.0, 45.0, 30.0]
      yaw: [15.0, 30.0, 15.0]
    u_limit: 2.5
    sigma_min: 0.001
    freeze_when_saturated: true
  observer:
    A: [-3.0, -8.0, -3.0, -3.0, -8.0, -3.0]
  adaptation_gain: 100.0
schemes:
- name: mmtla
  label: MMTLA (4 models of 5.53)
  kind: mmtla
  models:
    type: list
    values:
    - [-1, -1, 3, -1, -1, -1, -1, -1, 3, 3, -2, -2, -1, -1, -1, -1]
    - [1, 1, 4, 0, 1, 0, 0, 1, 4, 4, -1, -1, 1, 1, 1, 1]
    - [2, 2, 7, 1, 2, 1, 1, 2, 7, 7, 0, 0, 2, 2, 2, 2]
    - [3, 3, 8, 2, 3, 2, 2, 3, 8, 8, 1, 1, 3, 3, 3, 3]
  weights:
    method: gradient
    gamma: 1000.0
    normalized: true
    eps: 1.0e-06
    w0: [0.25, 0.25, 0.25, 0.25]
- name: single
  label: single adaptive model
  kind: single
  models:
    type: list
    values:
    - [3, 3, 8, 2, 3, 2, 2, 3, 8, 8, -2, -2, 3, 3, 3, 3]
- name: mmtla_offset_free
  label: MMTLA offset-free (EKF disturbance states, damped pivot)
  kind: mmtla
  models:
    type: list
    values:
    - [-1, -1, 3, -1, -1, -1, -1, -1, 3, 3, -2, -2, -1, -1, -1, -1]
    - [1, 1, 4, 0, 1, 0, 0, 1, 4, 4, -1, -1, 1, 1, 1, 1]
    - [2, 2, 7, 1, 2, 1, 1, 2, 7, 7, 0, 0, 2, 2, 2, 2]
    - [3, 3, 8, 2, 3, 2, 2, 3, 8, 8, 1, 1, 3, 3, 3, 3]
  weights:
    method: gradient
    gamma: 1000.0
    normalized: true
    eps: 1.0e-06
    w0: [0.25, 0.25, 0.25, 0.25]
  offset_free:
    disturbance: {q: 1000.0}
    # the pitch pivot A11 vanishes at the main rotor's thrust vertex: damp its inverse
    # below 0.3 (the thesis's 1e-3 chatters between the voltage limits there)
    sigma_min: 0.3
thesis:
  single:
    pitch: {mp: 12.02, mu: 0.0, ts: 3.33, ess: 0.0, tv: 3130.0, ce: 455.15, ise: 149.03, iae: 724.718}
    yaw: {mp: 0.68, mu: 0.0, ts: 7.7, ess: 0.0, tv: 2420.0, ce: 340.468, ise: 986.6, iae: 2100.0}
  mmtla:
    pitch: {mp: 9.91, mu: 0.0, ts: 3.04, ess: 0.0, tv: 915.017, ce: 412.83, ise: 148.6, iae: 669.71}
    yaw: {mp: 0.63, mu: 0.0, ts: 6.74, ess: 0.0, tv: 811.39, ce: 286.72, ise: 912.02, iae: 1930.0}
