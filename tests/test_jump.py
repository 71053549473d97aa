"""Jump-aware MMTLA (core/jump.py): re-seeding, pruning, the detector, the counters."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mmtla_control.core.bank import EstimatorBank
from mmtla_control.core.jump import JumpAwareScheme, JumpDetector, JumpSettings
from mmtla_control.core.weights import SecondLevelWeights
from mmtla_control.runner import build_parts, rows_for, run_scheme
from mmtla_control.scenario import ScenarioError, load_scenario, resolve_scenario


class Scalar:
    """``x' = u + theta x`` (n = p = 1)."""

    n, p = 1, 1

    def regressor(self, x, u):
        return np.array([float(u)]), np.array([[float(x[0])]])


def _bank(theta0, lower=-2.0, upper=3.0):
    return EstimatorBank(Scalar(), [[-4.0]], 5.0, [lower], [upper], theta0)


# --- re-seeding keeps the models in the box and the weights on the simplex -------------

box_models = arrays(float, (4, 1), elements=st.floats(-2.0, 3.0, allow_nan=False))
any_models = arrays(float, (4, 1), elements=st.floats(-1e3, 1e3, allow_nan=False))
weights4 = arrays(float, 4, elements=st.floats(-5.0, 5.0, allow_nan=False))
masks4 = arrays(bool, 4)


@settings(max_examples=60, deadline=None)
@given(box_models, any_models, masks4, weights4, masks4,
       st.floats(-10.0, 10.0, allow_nan=False))
def test_reseed_and_drop_keep_models_in_the_box_and_weights_on_the_simplex(
        theta0, new, which, w, drop, x):
    bank = _bank(theta0)
    bank.reset([0.3])
    bank.theta = np.minimum(bank.theta + 0.5, 3.0)  # adapted away from the placement
    before = bank.theta.copy()
    k = bank.reseed([x], new, which)
    assert k == int(which.sum())
    assert np.all(bank.theta >= bank.lower) and np.all(bank.theta <= bank.upper)
    np.testing.assert_array_equal(bank.theta[~which], before[~which])
    np.testing.assert_array_equal(bank.xhat[which], np.full((k, 1), x))
    np.testing.assert_array_equal(bank.errors([x])[which], 0.0)
    sw = SecondLevelWeights(4, w0=[0.1, 0.2, 0.3, 0.4])
    sw.reseed(w)
    assert np.all(sw.w >= 0.0) and abs(sw.w.sum() - 1.0) < 1e-12
    if drop.all():
        with pytest.raises(ValueError, match="every model"):
            sw.drop(drop)
        return
    sw.drop(drop)
    assert np.all(sw.w >= 0.0) and abs(sw.w.sum() - 1.0) < 1e-12
    np.testing.assert_array_equal(sw.w[drop], 0.0)


def test_a_re_added_model_is_not_free_in_the_least_squares_level():
    # model 0 explains the data best; model 2 is dropped and re-added with zero error.
    # Its rows of R keep the dropped model's history (fading at the forgetting rate), so
    # the minimizer of w^T R w does not hand it the weight before it has shown an error
    rng = np.random.default_rng(3)
    sw = SecondLevelWeights(3, method="algebraic", forgetting=3.0)
    for _ in range(200):
        E = np.stack([0.01 * rng.standard_normal(2), 1.0 + rng.standard_normal(2),
                      -1.0 + rng.standard_normal(2)])
        sw.step(E, 0.002)
    assert sw.w[0] > 0.95, sw.w
    sw.drop([False, False, True])
    for _ in range(5):  # the re-added model's error grows from zero
        E = np.stack([0.01 * rng.standard_normal(2), 1.0 + rng.standard_normal(2),
                      np.zeros(2)])
        sw.step(E, 0.002)
    assert sw.w[2] < 0.05 and sw.w[0] > 0.9, sw.w


def test_full_reseed_restores_the_initial_placement_and_zero_errors():
    bank = _bank([[-2.0], [3.0]])
    bank.reset([1.0])
    for _ in range(200):
        bank.step([1.0], 0.5, 1e-2)
    assert not np.allclose(bank.theta, bank.theta0)
    bank.reseed([0.7])
    np.testing.assert_array_equal(bank.theta, bank.theta0)
    np.testing.assert_array_equal(bank.errors([0.7]), 0.0)
    sw = SecondLevelWeights(2, w0=[0.25, 0.75])
    sw.w = np.array([1.0, 0.0])
    sw.reseed()
    np.testing.assert_array_equal(sw.w, [0.25, 0.75])


def test_reseed_refuses_wrong_shapes():
    bank = _bank([[-2.0], [3.0]])
    with pytest.raises(ValueError, match="shape"):
        bank.reseed([0.0], [[1.0]])
    with pytest.raises(ValueError, match="mask"):
        bank.reseed([0.0], None, [True])
    with pytest.raises(ValueError, match="state"):
        bank.reseed([0.0, 1.0])


# --- settings ----------------------------------------------------------------------------

@pytest.mark.parametrize("key, value, match", [
    ("threshold", 0.0, "threshold"), ("drift", 1.0, "drift"), ("z_cap", 5.0, "z_cap"),
    ("holdoff", -1.0, "holdoff"), ("noise_floor", 0.0, "noise_floor"),
    ("prune_weight", 1.0, "prune_weight"), ("prune_dwell", 0.0, "prune_dwell"),
    ("prune_band", 1.0, "prune_band"), ("noise_clip", 1.0, "noise_clip"),
    ("noise_clip", 0.5, "noise_clip"), ("noise_clip", -8.0, "noise_clip"),
    ("noise_clip", float("nan"), "noise_clip"), ("noise_clip", float("inf"), "noise_clip"),
    ("noise_clip", True, "noise_clip")])
def test_settings_name_the_bad_key(key, value, match):
    with pytest.raises(ValueError, match=f"jump_aware.{match}"):
        JumpSettings(**{key: value})


@pytest.mark.parametrize("clip", [0, 0.0, 8, 1.5])
def test_noise_clip_takes_zero_or_a_number_above_one(clip):
    s = JumpSettings.from_mapping({"noise_clip": clip})
    assert s.noise_clip == clip and JumpDetector(2, s).settings.noise_clip == clip
    assert JumpSettings.from_mapping(s.as_dict()) == s


def test_node_parameters_carry_every_setting():
    # the second level's read-only jump_aware.<key> parameters, declared from the
    # scenario's settings and read back into them (nodes/weights_node.py)
    pytest.importorskip("rclpy")
    from mmtla_control.nodes.weights_node import jump_params, jump_settings

    s = JumpSettings(noise_floor=(1e-3, 2e-3, 3e-3), noise_clip=8.0, settle=0.0)
    table = jump_params(s)
    assert {p.name for p in table} == {f"jump_aware.{k}" for k in s.as_dict()}
    assert jump_settings({p.name: p.default for p in table}) == s
    with pytest.raises(ValueError, match=r"parameter jump_aware\.noise_clip"):
        jump_settings({**{p.name: p.default for p in table}, "jump_aware.noise_clip": 1.0})


def test_settings_from_mapping_refuses_unknown_keys():
    with pytest.raises(ValueError, match="unknown key 'treshold'"):
        JumpSettings.from_mapping({"treshold": 1.0})
    s = JumpSettings.from_mapping({"noise_floor": [1e-3, 2e-3], "holdoff": 0.5})
    assert s.noise_floor == (1e-3, 2e-3) and s.as_dict()["noise_floor"] == [1e-3, 2e-3]


def test_prune_weight_must_leave_room_for_the_largest_weight():
    bank = _bank([[-2.0], [0.0], [3.0]])
    with pytest.raises(ValueError, match="prune_weight"):
        JumpAwareScheme("j", bank, SecondLevelWeights(3), JumpSettings(prune_weight=0.4))


# --- the detector on synthetic errors ------------------------------------------------------

def _noise(rng, K, n, color):
    """White or first-order coloured (pole 0.98 per sample) unit-variance noise."""
    e = rng.standard_normal((K, n))
    if color:
        a = 0.98
        for k in range(1, K):
            e[k] = a * e[k - 1] + np.sqrt(1 - a * a) * e[k]
    return e


@pytest.mark.parametrize("clip", [0.0, 2.0])  # 2: the lowest clip docs/jump_aware.md measures
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("color", [False, True])
def test_detector_is_silent_on_100_s_of_noise(seed, color, clip):
    dt, K, sigma = 2e-3, 50_000, 0.05
    det = JumpDetector(3, JumpSettings(noise_clip=clip))
    e = sigma * _noise(np.random.default_rng(seed), K, 3, color)
    alarms = sum(det.update(e[k], dt) for k in range(K))
    assert alarms == 0, f"{alarms} false alarms on noise (seed {seed}, coloured {color})"
    # clipped at C, the average settles at the fixed point of E min(x, C v) = v, x ~ chi^2_1
    # (sigma^2 units): 0.54 at C = 2
    expected = sigma**2 * (0.54 if clip == 2.0 else 1.0)
    np.testing.assert_allclose(det.var, expected, rtol=0.5, err_msg="noise variance estimate")


@pytest.mark.parametrize("seed", range(3))
def test_detector_fires_on_a_step_in_the_error_within_a_bounded_delay(seed):
    # the error ramp a parameter jump produces (e' = A e + W thetatilde: linear at first),
    # reaching 10 sigma in every state after 0.1 s: z = 1 + 1e4 tau^2 passes the drift 9
    # at tau = 28 ms and the CUSUM integral reaches the threshold 0.2 at tau = 45 ms
    dt, sigma, t_jump = 2e-3, 0.05, 6.0
    det = JumpDetector(3, JumpSettings())
    rng = np.random.default_rng(seed)
    t_alarm = None
    for k in range(5000):
        t = k * dt
        e = sigma * rng.standard_normal(3)
        if t >= t_jump:
            e += 10.0 * sigma * (t - t_jump) / 0.1
        if det.update(e, dt):
            t_alarm = t
            break
    assert t_alarm is not None and t_jump <= t_alarm <= t_jump + 0.07, t_alarm
    assert det.holding, "a hold-off starts at the alarm"


@pytest.mark.parametrize("seed", range(3))
def test_noise_clip_keeps_an_error_from_raising_its_own_threshold(seed):
    # an error growing in one state of three (as a jump of case 3.2 shows up: only the
    # arm's velocity error moves) at 0.5 /s on noise of 0.01: unclipped, every sample's
    # z stays under the drift (one state may reach 3 x 9 times its variance without
    # counting) while the variance it feeds grows with it, and nothing fires in 5 s although
    # the error reaches 250 sigma; clipped at 8 times the variance, the variance can grow
    # at most at 7 / noise_tau, and the error passes the drift within about 0.2 s
    dt, t_jump = 2e-3, 5.0
    fired = {}
    for clip in (0.0, 8.0):
        det = JumpDetector(3, JumpSettings(noise_floor=0.003, noise_clip=clip))
        rng = np.random.default_rng(seed)
        fired[clip] = None
        for k in range(int(10.0 / dt)):
            t = k * dt
            e = 0.01 * rng.standard_normal(3)
            if t >= t_jump:
                e[1] += 0.5 * (t - t_jump)
            if det.update(e, dt):
                fired[clip] = t - t_jump
                break
    assert fired[0.0] is None, fired
    assert fired[8.0] is not None and 0.1 < fired[8.0] < 0.3, fired


def test_probe_matches_detections_to_the_jumps_before_them(monkeypatch):
    # scripts/probe_jumps.py --summary: the figures of docs/jump_aware.md's detection lines
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    from probe_jumps import detections

    found, total, delays, other = detections(
        [[2.01, 2.3, 5.2, 8.7], [], [1.0]], [[2.0, 5.0, 8.0], [3.0], []])
    # 2.01 and 5.2 detect the jumps at 2 and 5; 2.3 comes after the jump at 2 was found,
    # 8.7 too long after the one at 8, 1.0 before any jump: three alarms that detect none
    assert (found, total, other) == (2, 4, 3)
    np.testing.assert_allclose(delays, [0.01, 0.2])
    # a hand-written schedule need not be sorted
    assert detections([[2.1, 5.1]], [[5.0, 2.0]])[:2] == (2, 2)


def test_detector_holds_off_after_start_and_after_an_alarm():
    st_ = JumpSettings(holdoff=0.5)
    det = JumpDetector(1, st_)
    big = np.array([10.0])
    assert not any(det.update(big, 0.01) for _ in range(50))  # 0.5 s hold-off
    fired = [det.update(big * 100, 0.01) for _ in range(10)]
    assert fired.count(True) == 1, "one alarm, then a hold-off"


@pytest.mark.parametrize("settle, second", [(0.1, True), (0.0, False)])
def test_after_a_reseeding_the_hold_off_ends_once_the_error_has_settled(settle, second):
    # an alarm, 0.3 s of noise-level error (the weights have converged), then a second
    # step 0.4 s after the alarm: with settle the hold-off is over and it is detected
    # within the first hold-off's second; without, the full 1 s hold-off swallows it
    dt = 0.002
    det = JumpDetector(1, JumpSettings(holdoff=1.0, settle=settle))
    rng = np.random.default_rng(3)
    alarms = []
    for k in range(1500):
        t = k * dt
        e = 0.01 * rng.standard_normal(1)
        if 1.2 <= t < 1.25 or t >= 1.65:
            e = e + 5.0
        if det.update(e, dt):
            alarms.append(t)
    assert alarms[0] == pytest.approx(1.2, abs=0.01), alarms
    late = [t for t in alarms[1:] if t < 2.2]
    if second:
        assert len(late) == 1 and 1.65 <= late[0] <= 1.7, alarms
    else:
        assert late == [], alarms


def test_an_alarm_soon_after_a_cut_hold_off_gets_the_full_hold_off():
    # alarm at 1.2 s; its hold-off is cut at about 1.35 s and a step at 1.4 s raises a
    # second alarm 0.2 s after the first: the bank had not settled, so the hold-off after
    # it is not cut, and a step 0.3 s later is not an alarm (no chain of early alarms)
    dt = 0.002
    det = JumpDetector(1, JumpSettings(holdoff=1.0, settle=0.1))
    rng = np.random.default_rng(4)
    alarms = []
    for k in range(1500):
        t = k * dt
        e = 0.01 * rng.standard_normal(1)
        if 1.2 <= t < 1.25 or 1.4 <= t < 1.45 or t >= 1.75:
            e = e + 5.0
        if det.update(e, dt):
            alarms.append(round(t, 3))
    assert len(alarms) == 2 and alarms[0] == pytest.approx(1.2, abs=0.01), alarms
    assert 1.4 <= alarms[1] <= 1.42, alarms
    assert not det.holding  # the full second hold-off ended at about 2.4 s


def test_the_start_hold_off_is_never_cut_short():
    # quiet errors at the start do not end the hold-off early: it learns the noise
    det = JumpDetector(1, JumpSettings(holdoff=0.5, settle=0.05))
    for _ in range(49):  # 0.49 s of quiet, ten times the settling time
        assert not det.update(np.array([1e-3]), 0.01)
        assert det.holding
    det.update(np.array([1e-3]), 0.01)
    assert not det.holding
    assert any(det.update(np.array([10.0]), 0.01) for _ in range(5))


# --- pruning and re-adding ------------------------------------------------------------------

def test_unused_model_is_pruned_after_the_dwell_and_added_where_the_hull_needs_it():
    # three models; the third has weight zero and has drifted next to the others: after the
    # dwell it is dropped and re-added at the placement point farthest from the kept hull
    bank = _bank([[-2.0], [0.5], [3.0]])
    w = SecondLevelWeights(3, gamma=0.0, w0=[0.5, 0.5, 0.0])
    js = JumpSettings(holdoff=0.1, prune_weight=1e-3, prune_dwell=0.3)
    sch = JumpAwareScheme("j", bank, w, js)
    sch.reset([0.0])
    bank.theta = np.array([[0.9], [1.0], [1.1]])  # all adapted towards theta = 1
    x = np.array([0.0])
    dt = 0.01
    for k in range(39):
        sch.observe(x, dt)
        assert sch.pruned == 0, f"pruned before the dwell at k = {k}"
    for _ in range(2):
        sch.observe(x, dt)
    assert sch.pruned == 1 and sch.added == 1
    # kept hull [0.9, 1.0]; farthest placement point is -2 (distance 2.9) vs 3 (2.0)
    np.testing.assert_allclose(bank.theta[:, 0], [0.9, 1.0, -2.0])
    assert w.w[2] == 0.0 and abs(w.w.sum() - 1.0) < 1e-12
    assert sch.counters()["detections"] == 0


def test_unused_model_already_where_the_hull_needs_it_is_left_alone():
    bank = _bank([[-2.0], [0.5], [3.0]])
    w = SecondLevelWeights(3, gamma=0.0, w0=[0.5, 0.5, 0.0])
    sch = JumpAwareScheme("j", bank, w, JumpSettings(holdoff=0.1, prune_dwell=0.3))
    sch.reset([0.0])
    bank.theta = np.array([[0.9], [1.0], [-2.0 + 0.01 * 5.0]])  # 1 % of the width off -2
    for _ in range(100):
        sch.observe(np.array([0.0]), 0.01)
    assert sch.pruned == 0 == sch.added
    np.testing.assert_allclose(bank.theta[:, 0], [0.9, 1.0, -1.95])


# --- closed loop: the SISO jump cases -----------------------------------------------------

def _run(name, *, changes=None, noise=None, horizon=None, seed=None, mode=None, jump=True,
         row=None):
    scn = load_scenario(resolve_scenario(name))
    rep = {}
    if mode is not None:
        rep["control_mode"] = mode
    if changes is not None:
        rep["theta_changes"] = [(t, np.asarray(v, float)) for t, v in changes]
    if noise is not None:
        rep["noise_std"] = noise
    if horizon is not None:
        rep["horizon"] = horizon
    if seed is not None:
        rep["seed"] = seed
    scn = dataclasses.replace(scn, **rep)
    if row is not None:  # a shipped row, with ``jump`` (a mapping) over its own settings
        spec = next(s for s in scn.schemes if s.name == row)
        if isinstance(jump, dict):
            spec = dataclasses.replace(spec, jump_aware={**spec.jump_aware, **jump})
    else:
        spec = next(s for s in scn.schemes if s.name == "mmtla")
        if jump:
            spec = dataclasses.replace(spec, name="mmtla_jump",
                                       jump_aware=jump if isinstance(jump, dict) else {})
    r = run_scheme(scn, spec)
    return r.result, r.metrics[scn.outputs[0]]


def test_case_3_1_jump_detected_within_50_ms_and_counters_consistent():
    res, _ = _run("case_3_1", changes=[(3.0, [-4.0])], horizon=5.0)
    c = res.counters
    assert c["detections"] == 1 == len(c["detection_times"]) == c["reseedings"]
    assert 3.0 <= c["detection_times"][0] <= 3.05, c["detection_times"]
    assert c["pruned"] == c["added"]
    # after the re-seeding the second level finds the new value: within 2 % of the box
    assert abs(res.theta_c[-1, 0] + 4.0) < 0.02 * 15.0, res.theta_c[-1]


def test_case_3_1_a_second_jump_soon_after_the_first_is_detected():
    # a drawn schedule of the siso_jumps_aware campaign (run 8): the second jump comes
    # 0.7 s after the first detection, inside what was its hold-off; detected within
    # 0.2 s, it costs a third less tracking error (RMS until the third jump: 2.99
    # against 4.56 when the full hold-off swallowed it)
    changes = [(11.90, [-3.25]), (12.62, [6.81]), (15.25, [-0.92])]
    res, met = _run("case_3_1", changes=changes, horizon=20.0)
    late, met_late = _run("case_3_1", changes=changes, horizon=20.0, jump={"settle": 0.0})
    times = res.counters["detection_times"]
    assert len(times) == 3 and 12.62 <= times[1] <= 12.82 and 15.25 <= times[2] <= 15.3, times
    assert late.counters["detection_times"][0] == times[0]
    assert all(t > 12.9 for t in late.counters["detection_times"][1:])
    t, e, e_late = res.t, res.x[:, 0] - res.yd[:, 0], late.x[:, 0] - late.yd[:, 0]
    k = (t >= 12.62) & (t < 15.25)
    assert np.sqrt(np.mean(e[k] ** 2)) < 0.75 * np.sqrt(np.mean(e_late[k] ** 2))
    assert met["rmse"] < met_late["rmse"]


@pytest.mark.parametrize("row", [None, "mmtla_ls_jump"])
@pytest.mark.parametrize("name, noise", [("case_3_1", 0.05), ("case_3_2", 0.005)])
def test_noise_only_100_s_no_reseeding(name, noise, row):
    # sampled control (zoh): the noise enters the bank's errors, the controller and the
    # weights; 0.05 is 0.4 % of case 3.1's amplitude of 12, 0.005 rad 0.25 % of case 3.2's 2
    res, _ = _run(name, changes=[], noise=noise, horizon=100.0, seed=7, mode="zoh", row=row)
    c = res.counters
    assert c["reseedings"] == 0 == c["detections"], c["detection_times"]
    assert c["pruned"] == c["added"]


@pytest.mark.parametrize("name", ["case_3_1", "case_3_2"])
def test_without_a_jump_the_scheme_is_thesis_exact_mmtla(name):
    # no alarm and no model unused for the dwell: the same arithmetic, bit for bit
    res, met = _run(name, changes=[], horizon=5.0)
    ref, met_ref = _run(name, changes=[], horizon=5.0, jump=False)
    assert res.counters["detections"] == 0 and res.counters["pruned"] == 0
    np.testing.assert_array_equal(res.x, ref.x)
    np.testing.assert_array_equal(res.theta_c, ref.theta_c)
    assert met["rmse"] == met_ref["rmse"]


@pytest.mark.parametrize("name", ["case_3_1", "case_3_2"])
def test_without_a_jump_the_least_squares_row_is_its_second_level_alone(name):
    # mmtla_ls_jump: the least-squares level with its forgetting rate, nothing re-seeded
    scn = dataclasses.replace(load_scenario(resolve_scenario(name)), theta_changes=[],
                              horizon=5.0)
    row = next(s for s in scn.schemes if s.name == "mmtla_ls_jump")
    plain = dataclasses.replace(row, name="ls", jump_aware=None)
    res, ref = run_scheme(scn, row).result, run_scheme(scn, plain).result
    assert res.counters["detections"] == 0 and res.counters["pruned"] == 0
    np.testing.assert_array_equal(res.x, ref.x)
    np.testing.assert_array_equal(res.theta_c, ref.theta_c)


@pytest.mark.parametrize("name, noise", [("case_3_1", None), ("case_3_2", None),
                                         ("case_3_2", 0.002)])
def test_least_squares_row_no_false_alarm_at_its_noise_floor(name, noise):
    # the row's floor (0.003) normalizes the detector's statistic wherever the learned
    # noise is smaller: without noise, and with noise (0.002 rad) under the floor
    res, _ = _run(name, changes=[], noise=noise, horizon=100.0, seed=8, mode="zoh",
                  row="mmtla_ls_jump")
    assert res.counters["reseedings"] == 0 == res.counters["detections"], \
        res.counters["detection_times"]


def test_case_3_2_lower_noise_floor_detects_sooner_and_overshoots_less():
    # a drawn schedule of the siso_jumps_aware campaign (run 107), two jumps 0.42 s apart:
    # at 0.01 (the gradient row's floor) each is detected about 0.2 s late or more and the
    # second re-seeding's transient overshoots the switching baseline; at the row's 0.003
    # errors about three times smaller count as evidence (both unclipped: the floor alone)
    changes = [(5.5679886962031215, [7.460367932770937, -35.12774908248402]),
               (5.991113102972747, [11.360052733697938, -36.36588681566638])]
    fine, m_fine = _run("case_3_2", changes=changes, horizon=9.0, row="mmtla_ls_jump",
                        jump={"noise_clip": 0.0})
    old, m_old = _run("case_3_2", changes=changes, horizon=9.0, row="mmtla_ls_jump",
                      jump={"noise_floor": 0.01, "noise_clip": 0.0})
    _, m_sw = _run("case_3_2", changes=changes, horizon=9.0, row="cezayirli")
    t_fine, t_old = fine.counters["detection_times"], old.counters["detection_times"]
    assert len(t_fine) == len(t_old) == 2, (t_fine, t_old)
    for (tj, _), a, b in zip(changes, t_fine, t_old):
        assert tj < a < b, (tj, a, b)
    assert m_fine["mp"] < m_sw["mp"] < m_old["mp"], (m_fine["mp"], m_sw["mp"], m_old["mp"])
    assert m_fine["rmse"] < m_old["rmse"] < m_sw["rmse"]


def test_case_3_2_noise_clip_detects_a_later_jump_inside_the_adapted_hull():
    # a drawn schedule of the siso_jumps_aware campaign (run 108): the second jump lands
    # inside the hull of the models as they have adapted after the first re-seeding. The
    # error of the second-level model grows over 0.2 s in the arm's velocity state alone;
    # unclipped, the noise variance it feeds grows with it (its std from 0.015 to 0.14)
    # and the jump is never detected: the tracking error peaks at 0.30 rad. With the
    # row's clip the second jump is detected 96 ms after it
    changes = [(8.274860393615146, [15.72606917900116, -34.00756043581595]),
               (11.717633881702106, [13.68121849203402, -32.256782976626404])]
    clip, m_clip = _run("case_3_2", changes=changes, horizon=14.0, row="mmtla_ls_jump")
    free, m_free = _run("case_3_2", changes=changes, horizon=14.0, row="mmtla_ls_jump",
                        jump={"noise_clip": 0.0})
    _, m_sw = _run("case_3_2", changes=changes, horizon=14.0, row="cezayirli")
    t_clip, t_free = clip.counters["detection_times"], free.counters["detection_times"]
    assert len(t_clip) == 2 and changes[1][0] < t_clip[1] < changes[1][0] + 0.15, t_clip
    assert len(t_free) == 1, t_free
    k = clip.t >= changes[1][0]
    peak = {name: np.max(np.abs(r.x[k, 0] - r.yd[k, 0])) for name, r in (("clip", clip),
                                                                          ("free", free))}
    assert peak["clip"] < 0.5 * peak["free"], peak
    assert m_clip["mp"] < m_sw["mp"] < m_free["mp"], (m_clip["mp"], m_sw["mp"], m_free["mp"])
    assert m_clip["rmse"] < m_free["rmse"] and m_clip["rmse"] < m_sw["rmse"]


def test_case_3_2_least_squares_level_shortens_the_reseeding_transient():
    # a drawn schedule of the siso_jumps_aware campaign (run 187): theta_2 needs
    # excitation after the re-seeding; the gradient level sits on a corner of the models
    # (theta_s = [16, -32.04] for 0.3 s, peak error 0.18 rad, M_p 9.2 %), the least-squares
    # level weighs every sample since the re-seeding (peak under the start-up's 6.4 %);
    # both rows with the same detector settings, so only the second level differs
    changes = [(6.61453503625528, [15.530885746231274, -35.02271422671584])]
    res_g, met_g = _run("case_3_2", changes=changes, horizon=9.0, row="mmtla_jump")
    res_l, met_l = _run("case_3_2", changes=changes, horizon=9.0, row="mmtla_ls_jump",
                        jump={"noise_floor": 0.01, "noise_clip": 0.0})
    _, met_s = _run("case_3_2", changes=changes, horizon=9.0, row="cezayirli")
    for res in (res_g, res_l):
        assert len(res.counters["detection_times"]) == 1
        assert 6.61 < res.counters["detection_times"][0] < 6.9
    after = res_l.t > 6.61

    def peak(res):
        return float(np.max(np.abs(res.x[after, 0] - res.yd[after, 0])))

    assert peak(res_l) < 0.7 * peak(res_g), (peak(res_l), peak(res_g))
    assert met_l["rmse"] < 0.85 * met_g["rmse"] and met_l["rmse"] < met_s["rmse"]
    assert met_l["mp"] < met_s["mp"] < met_g["mp"]


# --- the scenario option ---------------------------------------------------------------------

def _with_scheme(tmp_path, extra, kind="mmtla"):
    src = resolve_scenario("case_3_1").read_text()
    body = ("  - name: probe\n    kind: %s\n    models: {type: list, values: [[-7.0], [8.0]]}\n"
            % kind) + "".join(f"    {line}\n" for line in extra)
    p = tmp_path / "probe.yaml"
    p.write_text(src.replace("\nthesis:", "\n" + body + "thesis:", 1))
    return p


@pytest.mark.parametrize("kind, extra, match", [
    ("switching", ["switching: {kappa: 0.001}", "jump_aware: {}"], "only for kind 'mmtla'"),
    ("mmtla", ["jump_aware: {treshold: 1.0}"], r"schemes\[\d+\]\.jump_aware: unknown key"),
    ("mmtla", ["jump_aware: {drift: 0.5}"], r"schemes\[\d+\]\.jump_aware\.drift"),
    ("mmtla", ["jump_aware: [1, 2]"], "expected a mapping"),
])
def test_scenario_refuses_bad_jump_aware(tmp_path, kind, extra, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(_with_scheme(tmp_path, extra, kind))


@pytest.mark.parametrize("name", ["case_3_1", "case_3_2", "case_4_1", "case_4_2"])
def test_shipped_siso_scenarios_have_a_jump_aware_row(name):
    scn = load_scenario(resolve_scenario(name))
    spec = next(s for s in scn.schemes if s.name == "mmtla_jump")
    assert isinstance(build_parts(scn, spec).scheme, JumpAwareScheme)
    assert all(not isinstance(build_parts(scn, s).scheme, JumpAwareScheme)
               for s in scn.schemes
               if s.name not in ("mmtla_jump", "mmtla_ls_jump", "mmtla_ls_jump_window",
                                 "mmtla_ls_jump_window_start"))
    ls = [s for s in scn.schemes if s.name == "mmtla_ls_jump"]
    assert len(ls) == (name in ("case_3_1", "case_3_2"))
    for spec in ls:  # beside it: the same detector over the least-squares level
        scheme = build_parts(scn, spec).scheme
        assert isinstance(scheme, JumpAwareScheme) and scheme.weights.method == "algebraic"
        grad = next(s for s in scn.schemes if s.name == "mmtla_jump").jump_aware
        # ... with a lower noise floor and the noise variance clipped (docs/jump_aware.md),
        # every other setting the same
        assert spec.jump_aware == {**grad, "noise_floor": 0.003, "noise_clip": 8.0}
        assert grad["noise_floor"] == 0.01 and "noise_clip" not in grad


def test_rows_carry_the_counters_and_settings():
    scn = dataclasses.replace(load_scenario(resolve_scenario("case_3_1")), horizon=5.0)
    spec = next(s for s in scn.schemes if s.name == "mmtla_jump")
    row = rows_for(scn, [run_scheme(scn, spec)])[0]
    c = row["extra"]["counters"]
    assert c["detections"] == c["reseedings"] == len(c["detection_times"]) == 1
    assert c["pruned"] == c["added"] == 0
    assert row["extra"]["jump_aware"]["noise_floor"] == 0.01


def test_trms_lab_fidelity_noise_only_100_s_no_reseeding():
    # quantized encoders, sensor noise, delay, the EKF's estimate: no parameter changes
    scn = dataclasses.replace(load_scenario(resolve_scenario("trms_step")), horizon=100.0)
    base = next(s for s in scn.schemes if s.name == "mmtla")
    spec = dataclasses.replace(base, name="mmtla_jump", jump_aware={})
    c = run_scheme(scn, spec, "lab").result.counters
    assert c["detections"] == 0 == c["reseedings"], c["detection_times"]
    assert c["pruned"] == c["added"]
