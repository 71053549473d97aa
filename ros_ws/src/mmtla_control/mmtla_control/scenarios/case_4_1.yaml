# Thesis Section 4.5, case 1 (eq. 4.48-4.51), Table 4.1.
name: case_4_1
table: "4.1"
case: "4.1"
title: "Numerical example (4.48): MMTLA with 4 models vs a single adaptive model"
notes: >
  Gains as the thesis gives them (c1 = 3, c2 = 1; adaptation gains 10 and 25). The
  observer poles lambda are not given: -5, -5. Ge et al.'s direct adaptive controller
  is given only in outline (A.3); the baseline is a single adaptive model of the same
  structure, started at Ge et al.'s initial estimate [0, 0] projected onto the box,
  i.e. [0.5, 0]. The plant's input gain grows as exp(x1^2) (8100 at |x1| = 3, the
  reference amplitude), so a zero-order hold on u at 1 kHz makes the loop diverge once
  |x1| passes about 3 (the held -x1^2 cancellation goes stale): this case runs the
  continuous-time loop of the thesis (control law evaluated at every RK4 stage). d_min = 0.05 bounds d / ||w_d||_1 from below (the true value is >= 0.5).
plant:
  model: numerical_4_48
  x0: [0.5, 0.0]
theta:
  initial: [2.0, 0.5]
box: {lower: [0.5, -0.5], upper: [3.5, 1.5]}
reference: {type: sine, amp: 3.0, omega: 0.5}
horizon: 30.0
control_period: 0.002
substeps: 1
control_mode: continuous
seed: 0
metrics: {rate_hz: 100, band: 0.02}
common:
  controller: {c: [3.0, 1.0]}
  observer: {lambdas: [-5.0, -5.0]}
  adaptation_gain: [10.0, 25.0]
  d_min: 0.05
schemes:
  - name: mmtla
    label: "MMTLA (4 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[0.5, -0.5], [0.5, 1.5], [3.5, -0.5], [3.5, 1.5]]}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
  - name: mmtla_ls
    label: "MMTLA, least-squares level 2 (4 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[0.5, -0.5], [0.5, 1.5], [3.5, -0.5], [3.5, 1.5]]}
    weights: {method: algebraic, forgetting: 1.0}
  - name: single
    label: "single adaptive model at Ge et al.'s start (projected: [0.5, 0])"
    kind: single
    models: {type: list, values: [[0.5, 0.0]]}
  - name: mmtla_jump
    label: "MMTLA, jump-aware (4 adaptive models, re-seeded on a detected jump)"
    kind: mmtla
    models: {type: list, values: [[0.5, -0.5], [0.5, 1.5], [3.5, -0.5], [3.5, 1.5]]}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
    # docs/jump_aware.md: the detector, re-seeding and pruning, and these settings
    jump_aware: {threshold: 0.2, drift: 9.0, z_cap: 100.0, holdoff: 1.0, settle: 0.1, noise_tau: 1.0,
                 noise_floor: 0.01, prune: true, prune_weight: 0.001, prune_dwell: 10.0,
                 prune_band: 0.02}
thesis:
  single: {mp: 13.076, mu: 14.63, ts: 19.87, ess: 0.0, tc: [23.6, 18.7], tv: 5.53, ce: 1570.0, rmse: 0.072, ise: null, iae: null}
  mmtla: {mp: 9.94, mu: 8.60, ts: 10.8, ess: 0.0, tc: [9.8, 8.89], tv: 4.75, ce: 1540.0, rmse: 0.051, ise: null, iae: null}
