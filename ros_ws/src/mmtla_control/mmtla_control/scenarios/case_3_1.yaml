# Thesis Section 3.5, case 1 (eq. 3.84), Table 3.1.
name: case_3_1
table: "3.1"
case: "3.1"
title: "Numerical example (3.84): MMTLA with 2 models vs 6 fixed models with switching"
notes: >
  The thesis gives neither the virtual-input gains, the observer matrix nor the
  adaptation gain for this case; they were chosen once (tracking-error poles at -2,
  observer poles at -5, Gamma = 50) and are shared by every scheme. The reference is
  read as y_d = 12 sin(0.5 pi t).
plant:
  model: numerical_3_84
  x0: [0.0, 0.0, 0.0]
theta:
  initial: [5.0]
  changes:
    - {t: 4.0, value: [-5.0]}
    - {t: 8.0, value: [5.0]}
box: {lower: [-7.0], upper: [8.0]}
reference: {type: sine, amp: 12.0, omega: 1.5707963267948966}
horizon: 30.0
control_period: 0.002
substeps: 1
control_mode: continuous
seed: 0
metrics: {rate_hz: 100, band: 0.02}
common:
  controller: {c: [4.0, 4.0]}
  observer: {A: [-5.0, -5.0, -5.0]}
  adaptation_gain: 50.0
schemes:
  - name: mmtla
    label: "MMTLA (2 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[-7.0], [8.0]]}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
  - name: mmtla_ls
    label: "MMTLA, least-squares level 2 (2 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[-7.0], [8.0]]}
    weights: {method: algebraic, forgetting: 1.0}
  - name: cezayirli
    label: "Cezayirli et al. (6 fixed models, switching)"
    kind: switching
    models: &switch_models {type: list, values: [[-7.0], [-4.0], [-1.0], [2.0], [5.0], [8.0]]}
    switching: &switch {index: instantaneous, kappa: 0.001}
  - name: mmtla_jump
    label: "MMTLA, jump-aware (2 adaptive models, re-seeded on a detected jump)"
    kind: mmtla
    models: {type: list, values: [[-7.0], [8.0]]}
    weights: {method: gradient, gamma: 1000.0, normalized: true, eps: 1.0e-6}
    # docs/jump_aware.md: the detector, re-seeding and pruning, and these settings
    jump_aware: &jump_aware {threshold: 0.2, drift: 9.0, z_cap: 100.0, holdoff: 1.0, settle: 0.1,
                             noise_tau: 1.0, noise_floor: 0.01, prune: true, prune_weight: 0.001,
                             prune_dwell: 10.0, prune_band: 0.02}
  - name: mmtla_ls_jump
    label: "MMTLA, jump-aware, least-squares level 2 (2 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[-7.0], [8.0]]}
    # docs/jump_aware.md#over-the-least-squares-second-level: the forgetting rate (1/s),
    # the noise floor and the clip of the noise variance; mmtla_jump's detector settings
    # otherwise
    weights: {method: algebraic, forgetting: 3.0}
    jump_aware: &ls_jump {<<: *jump_aware, noise_floor: 0.003, noise_clip: 8.0}
  - name: mmtla_ls_jump_window
    label: "MMTLA, jump-aware, least-squares level 2, recovery window (2 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[-7.0], [8.0]]}
    weights: {method: algebraic, forgetting: 3.0}
    jump_aware: *ls_jump
    # docs/jump_aware.md#the-recovery-window: for 0.5 s after each detection the
    # tracking-error poles are 3 times the scenario's (core/recovery_window.py)
    recovery_window: &window {speed: 3.0, time: 0.5}
  - name: mmtla_ls_jump_window_start
    label: "MMTLA, jump-aware, least-squares level 2, recovery window also at the start (2 adaptive models)"
    kind: mmtla
    models: {type: list, values: [[-7.0], [8.0]]}
    weights: {method: algebraic, forgetting: 3.0}
    jump_aware: *ls_jump
    # docs/jump_aware.md#the-start-up-window: the same window at t = 0 as well
    recovery_window: {<<: *window, at_start: true}
  - name: cezayirli_start
    label: "Cezayirli et al. (6 fixed models, switching), start-up window"
    kind: switching
    models: *switch_models
    switching: *switch
    # the baseline with the same start-up window (it has no detector, so no other
    # window): beside mmtla_ls_jump_window_start, what the estimation buys
    recovery_window: {<<: *window, at_start: true}
thesis:
  cezayirli: {mp: 6.41, mu: 3.08, ts: 18.02, ess: 0.0165, tc: [22.19], tv: 367.04, ce: 8240.0, rmse: 0.2402, ise: null, iae: null}
  mmtla: {mp: 5.16, mu: 2.08, ts: 17.5, ess: 0.0165, tc: [22.19], tv: 359.5, ce: 7400.0, rmse: 0.2091, ise: null, iae: null}
