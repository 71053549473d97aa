# Plant faults over the TRMS step case (fault-injection suite, not a thesis table).
name: trms_faults
table: null
case: null
title: 'TRMS step with plant faults: 30 % tail-rotor gain loss at 30 s, pitch encoder stuck 45-47 s'
notes: 'The trms_step case (same gains, observer, EKF, models) run for 60 s with two faults of the fault-injection
  suite once the step responses have settled: at t = 30 s the tail rotor loses 30 % of its gain (kt x
  0.7; the same loss of the main rotor makes the 0.5 rad pitch unreachable within +-2.5 V), and from t
  = 45 s the pitch encoder sticks for 2 s (its reading holds while the joint moves). The metrics report
  each fault''s peak error and the time until the true output is back in the 2 % band (null: not back
  before the next event or the end). No thesis figures.'
plant:
  model: trms
  fidelity: thesis
  options:
    cross_sign: thesis
  changes:
  - t: 30.0
    scale:
      kt: 0.7
  faults:
  - t: 45.0
    stuck: pitch
    duration: 2.0
reference:
  pitch:
    type: step
    value: 0.5
  yaw:
    type: step
    value: 1.0
horizon: 60.0
control_period: 0.001
seed: 0
metrics:
  rate_hz: 1000.0
  band: 0.02
box:
  lower:
  - -1
  - -1
  - 3
  - -1
  - -1
  - -1
  - -1
  - -1
  - 3
  - 3
  - -2
  - -2
  - -1
  - -1
  - -1
  - -1
  upper:
  - 3
  - 3
  - 8
  - 2
  - 3
  - 2
  - 2
  - 3
  - 8
  - 8
  - 1
  - 1
  - 3
  - 3
  - 3
  - 3
ekf:
  Q: 0.3333333333333333
  R: 0.03333333333333333
  P0: 1.0
  theta: nominal
  noise_time: continuous
common:
  controller:
    gains:
      pitch:
      - 60.0
      - 45.0
      - 30.0
      yaw:
      - 15.0
      - 30.0
      - 15.0
    u_limit: 2.5
    sigma_min: 0.001
    freeze_when_saturated: true
  observer:
    A:
    - -3.0
    - -8.0
    - -3.0
    - -3.0
    - -8.0
    - -3.0
  adaptation_gain: 100.0
schemes:
- name: mmtla
  label: MMTLA (4 models of 5.53)
  kind: mmtla
  models:
    type: list
    values:
    - - -1
      - -1
      - 3
      - -1
      - -1
      - -1
      - -1
      - -1
      - 3
      - 3
      - -2
      - -2
      - -1
      - -1
      - -1
      - -1
    - - 1
      - 1
      - 4
      - 0
      - 1
      - 0
      - 0
      - 1
      - 4
      - 4
      - -1
      - -1
      - 1
      - 1
      - 1
      - 1
    - - 2
      - 2
      - 7
      - 1
      - 2
      - 1
      - 1
      - 2
      - 7
      - 7
      - 0
      - 0
      - 2
      - 2
      - 2
      - 2
    - - 3
      - 3
      - 8
      - 2
      - 3
      - 2
      - 2
      - 3
      - 8
      - 8
      - 1
      - 1
      - 3
      - 3
      - 3
      - 3
  weights:
    method: gradient
    gamma: 1000.0
    normalized: true
    eps: 1.0e-06
    w0:
    - 0.25
    - 0.25
    - 0.25
    - 0.25
- name: single
  label: single adaptive model
  kind: single
  models:
    type: list
    values:
    - - 3
      - 3
      - 8
      - 2
      - 3
      - 2
      - 2
      - 3
      - 8
      - 8
      - -2
      - -2
      - 3
      - 3
      - 3
      - 3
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
- name: mmtla_jump
  label: MMTLA jump-aware (detector, re-seeding, pruning)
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
  # docs/jump_aware.md: the detector, re-seeding and pruning, and these settings
  jump_aware: {threshold: 0.2, drift: 9.0, z_cap: 100.0, holdoff: 1.0, settle: 0.1, noise_tau: 1.0,
               noise_floor: 0.01, prune: true, prune_weight: 0.001, prune_dwell: 10.0,
               prune_band: 0.02}
