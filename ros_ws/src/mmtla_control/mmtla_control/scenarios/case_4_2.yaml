# Thesis Section 4.5, case 2: cart-pendulum (4.52-4.57), Table 4.3.
name: case_4_2
table: "4.3"
case: "4.2"
title: "Cart-pendulum (4.52-4.55): MMTLA with 8 models vs a single adaptive model"
notes: >
  Gains as the thesis gives them (c1 = 8, c2 = 10; adaptation gains 1, 1, 1). The
  observer poles are not given: -5, -5. The baseline is a single adaptive model of the
  same structure started at Ge et al.'s initial estimate [0, 0, 0] (A.3 gives only an
  outline of Ge et al.'s controller). d_min = 0.05 bounds d / ||w_d||_1 from below (the
  true value is >= 0.35); models with theta_3 < 0 have d < 0 and sit on that floor.
plant:
  model: cart_pendulum
  x0: [0.0, 0.0]
theta:
  initial: [1.2, -0.1, 0.8]
box: {lower: [-3.0, -0.4, -3.0], upper: [3.0, 0.4, 3.0]}
reference: {type: sine, amp: 0.5235987755982988, omega: 1.0}
horizon: 50.0
control_period: 0.002
substeps: 1
control_mode: continuous
seed: 0
metrics: {rate_hz: 100, band: 0.02}
common:
  controller: {c: [8.0, 10.0]}
  observer: {lambdas: [-5.0, -5.0]}
  adaptation_gain: [1.0, 1.0, 1.0]
  d_min: 0.05
schemes:
  - name: mmtla
    label: "MMTLA (8 adaptive models)"
    kind: mmtla
    models: {type: vertices}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
  - name: mmtla_ls
    label: "MMTLA, least-squares level 2 (8 adaptive models)"
    kind: mmtla
    models: {type: vertices}
    weights: {method: algebraic, forgetting: 1.0}
  - name: single
    label: "single adaptive model at Ge et al.'s start [0, 0, 0]"
    kind: single
    models: {type: list, values: [[0.0, 0.0, 0.0]]}
  - name: mmtla_jump
    label: "MMTLA, jump-aware (8 adaptive models, re-seeded on a detected jump)"
    kind: mmtla
    models: {type: vertices}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
    # docs/jump_aware.md: the detector, re-seeding and pruning, and these settings
    jump_aware: {threshold: 0.2, drift: 9.0, z_cap: 100.0, holdoff: 1.0, settle: 0.1, noise_tau: 1.0,
                 noise_floor: 0.01, prune: true, prune_weight: 0.001, prune_dwell: 10.0,
                 prune_band: 0.02}
thesis:
  single: {mp: 70.35, mu: 5.4, ts: 18.62, ess: 0.0, tc: [20.1, 40.3, 30.56], tv: 3.54, ce: 1217.0, rmse: 0.0663, ise: null, iae: null}
  mmtla: {mp: 52.7, mu: 4.57, ts: 9.47, ess: 0.0, tc: [7.72, 40.1, 25.1], tv: 1.74, ce: 1091.0, rmse: 0.0662, ise: null, iae: null}
