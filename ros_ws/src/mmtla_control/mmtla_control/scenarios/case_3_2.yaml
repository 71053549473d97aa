# Thesis Section 3.5, case 2: one-link robot arm on a brushed DC motor (3.86-3.89), Table 3.3.
name: case_3_2
table: "3.3"
case: "3.2"
title: "Robot arm (3.86-3.89): MMTLA with 4 models vs 24 fixed models with switching"
notes: >
  theta = [1/J_l, -L_l/J_l] is taken as the thesis states it ([10, -33], then
  [14.5, -36.7] after the load change at t = 10 s); Table 3.2's constants with the
  stated m0, r0 give other values (about [3.95, -23.3]), so they are used only for
  rho0, rho1, rho2 and B_f. The thesis gives no gains for this case either: error
  poles at -5 (c = [125, 75, 15]), observer poles at -10, Gamma = 100, shared by
  every scheme. Reference read as y_d = 2 (1 - exp(-0.6 t)) sin(1.8 pi t).
plant:
  model: robot_arm
  x0: [0.0, 0.0, 0.0]
theta:
  initial: [10.0, -33.0]
  changes:
    - {t: 10.0, value: [14.5, -36.7]}
box: {lower: [7.0, -37.0], upper: [16.0, -32.0]}
reference: {type: exp_rise_sine, amp: 2.0, a: 0.6, omega: 5.654866776461628}
horizon: 40.0
control_period: 0.002
substeps: 1
control_mode: continuous
seed: 0
metrics: {rate_hz: 100, band: 0.02}
common:
  controller: {c: [125.0, 75.0, 15.0]}
  observer: {A: [-10.0, -10.0, -10.0]}
  adaptation_gain: 100.0
schemes:
  - name: mmtla
    label: "MMTLA (4 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[7.0, -37.0], [7.0, -32.0], [16.0, -37.0], [16.0, -32.0]]}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
  - name: mmtla_ls
    label: "MMTLA, least-squares level 2 (4 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[7.0, -37.0], [7.0, -32.0], [16.0, -37.0], [16.0, -32.0]]}
    weights: {method: algebraic, forgetting: 1.0}
  - name: cezayirli
    label: "Cezayirli et al. (24 fixed models, switching)"
    kind: switching
    models: &switch_models
      type: list
      values: [[11.5, -34.5], [11.5, -36.0], [11.5, -34.0], [11.5, -32.0],
               [7.0, -34.5], [7.0, -36.0], [7.0, -34.0], [7.0, -32.0],
               [9.0, -34.5], [9.0, -36.0], [9.0, -34.0], [9.0, -32.0],
               [11.0, -34.5], [11.0, -36.0], [11.0, -34.0], [11.0, -32.0],
               [13.0, -34.5], [13.0, -36.0], [13.0, -34.0], [13.0, -32.0],
               [16.0, -34.5], [16.0, -36.0], [16.0, -34.0], [16.0, -32.0]]
    switching: &switch {index: instantaneous, kappa: 0.001}
  - name: mmtla_jump
    label: "MMTLA, jump-aware (4 adaptive models, re-seeded on a detected jump)"
    kind: mmtla
    models: {type: list, values: [[7.0, -37.0], [7.0, -32.0], [16.0, -37.0], [16.0, -32.0]]}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
    # docs/jump_aware.md: the detector, re-seeding and pruning, and these settings
    jump_aware: &jump_aware {threshold: 0.2, drift: 9.0, z_cap: 100.0, holdoff: 1.0, settle: 0.1,
                             noise_tau: 1.0, noise_floor: 0.01, prune: true, prune_weight: 0.001,
                             prune_dwell: 10.0, prune_band: 0.02}
  - name: mmtla_ls_jump
    label: "MMTLA, jump-aware, least-squares level 2 (4 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[7.0, -37.0], [7.0, -32.0], [16.0, -37.0], [16.0, -32.0]]}
    # docs/jump_aware.md#over-the-least-squares-second-level: the forgetting rate (1/s),
    # the noise floor and the clip of the noise variance; mmtla_jump's detector settings
    # otherwise
    weights: {method: algebraic, forgetting: 3.0}
    jump_aware: &ls_jump {<<: *jump_aware, noise_floor: 0.003, noise_clip: 8.0}
  - name: mmtla_ls_jump_window
    label: "MMTLA, jump-aware, least-squares level 2, recovery window (4 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[7.0, -37.0], [7.0, -32.0], [16.0, -37.0], [16.0, -32.0]]}
    weights: {method: algebraic, forgetting: 3.0}
    jump_aware: *ls_jump
    # docs/jump_aware.md#the-recovery-window: for 0.5 s after each detection the
    # tracking-error poles are 3 times the scenario's (core/recovery_window.py)
    recovery_window: &window {speed: 3.0, time: 0.5}
  - name: mmtla_ls_jump_window_start
    label: "MMTLA, jump-aware, least-squares level 2, recovery window also at the start (4 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[7.0, -37.0], [7.0, -32.0], [16.0, -37.0], [16.0, -32.0]]}
    weights: {method: algebraic, forgetting: 3.0}
    jump_aware: *ls_jump
    # docs/jump_aware.md#the-start-up-window: the same window at t = 0 as well
    recovery_window: {<<: *window, at_start: true}
  - name: cezayirli_start
    label: "Cezayirli et al. (24 fixed models, switching), start-up window"
    kind: switching
    models: *switch_models
    switching: *switch
    # the baseline with the same start-up window (it has no detector, so no other
    # window): beside mmtla_ls_jump_window_start, what the estimation buys
    recovery_window: {<<: *window, at_start: true}
thesis:
  cezayirli: {mp: 57.87, mu: 21.3, ts: 27.2, ess: 0.134, tc: [32.1, 29.25], tv: 10.52, ce: 1850.0, rmse: 0.4037, ise: null, iae: null}
  mmtla: {mp: 22.17, mu: 6.3, ts: 23.9, ess: 0.093, tc: [26.7, 25.1], tv: 10.50, ce: 1770.0, rmse: 0.2916, ise: null, iae: null}
