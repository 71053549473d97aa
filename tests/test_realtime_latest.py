"""Real time, newest sample wins: the sequencing rule (ROS-free) and the loop's recovery
from a stalled node (SIGSTOP, then SIGCONT), measured by the plant on its grid."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from mmtla_control.nodes.sequencing import LatestSequencer


class Recorder:
    """A LatestSequencer whose callbacks log what the node would do."""

    def __init__(self) -> None:
        self.log: list[tuple] = []
        self.seq = LatestSequencer(lambda k, y: self.log.append(("a", k, y)),
                                   lambda k, u, final: self.log.append(("b", k, u, final)))


def test_in_order_streams_are_applied_as_in_lockstep():
    r = Recorder()
    for k in range(3):
        r.seq.push_a(k, f"y{k}")
        r.seq.push_b(k, f"u{k}")
    assert r.log == [("a", 0, "y0"), ("b", 0, "u0", True), ("a", 1, "y1"),
                     ("b", 1, "u1", True), ("a", 2, "y2"), ("b", 2, "u2", True)]
    assert (r.seq.skipped, r.seq.held, r.seq.late, r.seq.stale) == (0, 0, 0, 0)


def test_a_newer_sample_advances_over_the_skipped_ones_with_the_held_command():
    """After A(0), B(0), the node was late: A(1), A(2) were overwritten and A(3) is the
    newest. It advances over 1 and 2 (no A: skipped) with the newest command, u0
    (held), publishing only after the last advance, then applies A(3)."""
    r = Recorder()
    r.seq.push_a(0, "y0")
    r.seq.push_b(0, "u0")
    r.seq.push_a(3, "y3")
    assert r.log[2:] == [("b", 1, "u0", False), ("b", 2, "u0", True), ("a", 3, "y3")]
    assert (r.seq.skipped, r.seq.held) == (2, 2)
    assert (r.seq.k, r.seq.phase) == (3, "b")


def test_a_sample_before_its_predecessors_command_predicts_with_the_held_one():
    """A(1) comes while B(0) is still missing: newest wins, the step 0 -> 1 uses the held
    command (none yet: None, the node's zero command); B(0) coming afterwards is late
    but becomes the held command."""
    r = Recorder()
    r.seq.push_a(0, "y0")
    r.seq.push_a(1, "y1")
    assert r.log == [("a", 0, "y0"), ("b", 0, None, True), ("a", 1, "y1")]
    assert (r.seq.skipped, r.seq.held) == (0, 1)
    r.seq.push_b(0, "u0")
    assert r.seq.late == 1 and len(r.log) == 3
    r.seq.push_a(2, "y2")  # B(1) missing: held is the late u0
    assert r.log[3] == ("b", 1, "u0", True)


def test_commands_of_skipped_steps_are_used_when_they_came():
    """B(1) and B(2) came, A(1), A(2) did not (lost): the advance uses them, not a held one."""
    r = Recorder()
    r.seq.push_a(0, "y0")
    r.seq.push_b(0, "u0")
    r.seq.push_b(1, "u1")
    r.seq.push_b(2, "u2")
    r.seq.push_a(3, "y3")
    assert r.log[2:] == [("b", 1, "u1", False), ("b", 2, "u2", True), ("a", 3, "y3")]
    assert (r.seq.skipped, r.seq.held) == (2, 0)


def test_a_command_before_its_sample_waits_for_it_and_stale_samples_are_refused():
    r = Recorder()
    r.seq.push_b(0, "u0")  # the bank may get the command before the estimate
    assert r.log == []
    r.seq.push_a(0, "y0")
    assert r.log == [("a", 0, "y0"), ("b", 0, "u0", True)]
    r.seq.push_a(0, "y0 again")
    r.seq.push_a(1, "y1")
    r.seq.push_a(1, "y1 again")
    assert r.seq.stale == 2 and r.log[-1] == ("a", 1, "y1")


def test_commands_far_ahead_are_bounded():
    r = Recorder()
    r.seq.push_a(0, "y0")
    for k in range(1, 100):
        r.seq.push_b(k, f"u{k}")
    assert len(r.seq.b) <= r.seq.keep


def test_realtime_stats_windows_and_tick_lateness():
    from mmtla_control.nodes.plant_node import RealtimeStats

    st = RealtimeStats(keep=1000, window=100)
    assert "grid_latency_p99_ms" not in st.summary()  # no grid times given: no figure
    for k in range(300):  # 1 ms, then 2 ms, then 3 ms; from the grid 0.5 ms more
        st.add((1 + k // 100) * 1e-3, k, (1.5 + k // 100) * 1e-3)
        st.tick(0.5e-3)
    s = st.summary()
    assert s["latency_p99_by_window_ms"] == "1.000,2.000,3.000"
    assert s["tick_late_p99_ms"] == pytest.approx(0.5)
    # 100 each of 1.5, 2.5, 3.5 ms: the median 2.5, the p99 at rank 0.99 * 299 = 296.01
    assert s["grid_latency_p50_ms"] == pytest.approx(2.5)
    assert s["grid_latency_p99_ms"] == pytest.approx(3.5)
    assert s["grid_latency_max_ms"] == pytest.approx(3.5)


# -- the loop's recovery after a stalled node -----------------------------------------

rclpy = pytest.importorskip("rclpy")

DT = 0.005  # 200 Hz
STALL = 0.050  # SIGSTOP for 50 ms (10 periods)
RECOVERY = 3  # periods after SIGCONT by which the loop is back on the grid
STALLS = 5


def _timing_loop(tmp_path, domain: int, node_env=None, compose: bool | str = False):
    from rosproc import scenario_variant
    from test_nodes_lockstep import Loop

    scn = scenario_variant("trms_step", tmp_path, name="trms_step_200hz", horizon=60.0,
                           control_period=DT)
    steps = int(round(60.0 / DT))
    loop = Loop("mmtla", steps, domain, scenario=str(scn),
                plant_params={"mode": "realtime", "publish_timing": "true",
                              "stats_warmup": "1.0"},
                node_params={n: {"mode": "realtime"}
                             for n in ("ekf", "bank", "weights", "controller")},
                watch="diagnostics", node_env=node_env, compose=compose)
    timing: list[tuple[int, float, float]] = []
    from std_msgs.msg import Float64MultiArray

    from mmtla_control.nodes.topics import record_qos

    loop.node.create_subscription(
        Float64MultiArray, "debug/timing",
        lambda m: timing.append((int(m.data[0]), m.data[1], m.data[2])), record_qos())
    return loop, timing


def recovery_periods(timing: list[tuple[int, float, float]], t_cont: float,
                     dt: float) -> int:
    """Whole periods from SIGCONT to the sample of the first period answered within it
    (``arrived`` finite: the command came before the plant's next tick) among those
    whose sample went out after SIGCONT: the loop back on its grid."""
    for _k, sent, arrived in sorted(timing):
        if np.isfinite(sent) and sent >= t_cont and np.isfinite(arrived):
            return int(np.floor((sent - t_cont) / dt))
    return 10**6


def extra_for_floor(p: float, stalls: int, alpha: float = 1e-3) -> int:
    """Periods to allow on top of the recovery for misses at the loop's undisturbed rate
    ``p``: the first e + 1 periods after a recovery all missed by chance has probability
    p ** (e + 1), kept under ``alpha`` over all the stalls."""
    if p <= 0.0:
        return 0
    if p >= 1.0:
        return 10**6
    return max(0, int(np.ceil(np.log(alpha / stalls) / np.log(p))) - 1)


def _wait(loop, timing, until, deadline):
    while not until():
        assert time.monotonic() < deadline, "timed out"
        assert not loop.procs.dead(), loop.procs.dead()
        loop.ex.spin_once(timeout_sec=0.01)


def longest_miss_run(timing: list[tuple[int, float, float]],
                     away: list[tuple[float, float]]) -> int:
    """The longest run of consecutive missed periods (no command by the next tick) among
    the periods whose sample went out outside the time windows ``away``: the loop's own
    bursts of misses when nothing is stalled on purpose."""
    run = longest = 0
    for _k, sent, arrived in sorted(timing):
        if not np.isfinite(sent) or any(a <= sent <= b for a, b in away):
            run = 0
            continue
        run = 0 if np.isfinite(arrived) else run + 1
        longest = max(longest, run)
    return longest


def host_stalled(gaps: list[list[float]], start: float, end: float) -> bool:
    """Whether the reference thread was kept from running a period or more at some time
    in ``[start, end]`` (its ``gaps``: wake-up time and lateness)."""
    return any(woke - lag < end and woke > start for woke, lag in gaps)


@pytest.mark.parametrize("victim", ["ekf", "controller", "plant", "bank", "ekf_controller",
                                    "plant_loop"])
def test_after_a_stall_of_one_node_the_loop_is_back_on_the_grid_within_3_periods(
        tmp_path, victim):
    """SIGSTOP for 50 ms to one node of the real-time loop, then SIGCONT, five times
    (the first included: the first stall of a run took 6-34 periods while the plant's
    first watchdog warning paid for rclpy's logger's first use of ``inspect``, which the
    nodes now do at start-up, ``spin.warm_logging``): each time the loop answers
    a sample within its period again at most 3 periods after SIGCONT (newest sample
    wins: no backlog to work through). Tolerances from the measured floor: the share of
    periods the loop missed undisturbed before the stalls allows the chance misses right
    after a recovery (:func:`extra_for_floor`: 1 period at 0.1-1 %); on a loaded host
    misses come in bursts, and one can fall right after the loop is back, so a recovery
    may take the allowed periods plus the longest burst the loop showed undisturbed in
    the same run (outside the stalls and their first 0.5 s; seen in CI: recoveries 0, 0,
    0, 6, 0 with a burst of 4), and a stall in whose recovery the reference thread
    (tests/floor.py, sleeping to the same grid meanwhile) was itself kept from running a
    period or more is the host's; the median of the five must hold the 3 periods either
    way, and on a quiet host (no burst) every recovery must. ``ekf_controller``: the
    EKF and the controller composed in one process (``mmtla-ekf-controller``), stalled
    together; ``plant_loop``: the plant with them (``trms-plant-loop``), the rig's tick
    stalled with its controller."""
    from floor import read_reference, start_reference

    loop, timing = _timing_loop(tmp_path, 160 + os.getpid() % 20,
                                compose={"ekf_controller": "path",
                                         "plant_loop": "rig"}.get(victim, "none"))
    pid = loop.procs.procs[victim].pid
    recoveries: list[tuple[int, float]] = []
    ref = None
    try:
        loop.start()
        ref = start_reference(DT, 4.0 + STALLS * 1.5)
        deadline = time.monotonic() + 50.0
        _wait(loop, timing, lambda: len(timing) >= 600, deadline)  # 3 s undisturbed
        floor = float(np.mean([not np.isfinite(a) for _, _, a in timing[200:]]))
        for _ in range(STALLS):
            os.kill(pid, signal.SIGSTOP)
            time.sleep(STALL)
            os.kill(pid, signal.SIGCONT)
            t_cont = time.monotonic()
            n = len(timing)
            _wait(loop, timing, lambda n=n: len(timing) >= n + 200, deadline)
            recoveries.append((recovery_periods(timing, t_cont, DT), t_cont))
    finally:
        if ref is not None:
            host = read_reference(ref)
        codes = loop.close()
    assert all(c == 0 for c in codes.values()), codes
    allowed = RECOVERY + extra_for_floor(floor, STALLS)
    burst = longest_miss_run(timing, [(t - 2 * STALL, t + 0.5) for _, t in recoveries])
    own = [r for r, t in recoveries
           if not host_stalled(host["gaps"], t, t + (r + 1) * DT)]
    print(f"{victim}: recovery after each stall {[r for r, _ in recoveries]} periods "
          f"({len(recoveries) - len(own)} with the host stalled); undisturbed misses "
          f"{floor:.2%}, longest burst {burst}, allowed {allowed}; reference thread p99 "
          f"wake-up {host['wake_p99_ms']:.2f} ms, {host['missed']} of {host['periods']} late")
    assert np.median([r for r, _ in recoveries]) <= allowed, (victim, recoveries)
    assert all(r <= allowed + burst for r in own), (victim, recoveries, burst)


def test_recovery_is_counted_from_sigcont_to_the_first_period_answered_in_time():
    nan = float("nan")
    t = 100.0
    timing = [(0, t - 0.004, nan), (1, t + 0.001, nan), (2, t + 0.006, nan),
              (3, t + 0.011, t + 0.012), (4, t + 0.016, t + 0.017)]
    assert recovery_periods(timing, t, DT) == 2  # the sample of step 3: 2 whole periods on
    assert recovery_periods(timing[3:], t, DT) == 2
    assert recovery_periods(timing[:3], t, DT) == 10**6  # never back
    assert extra_for_floor(0.0, 5) == 0
    assert extra_for_floor(0.005, 5) == 1  # a chance miss right after: 0.5 % per stall
    assert extra_for_floor(1e-5, 5) == 0
    nan = float("nan")
    runs = [(0, 1.0, nan), (1, 1.005, nan), (2, 1.01, 1.011), (3, 1.015, nan),
            (4, 1.02, nan), (5, 1.025, nan), (6, 1.03, 1.031)]
    assert longest_miss_run(runs, []) == 3
    assert longest_miss_run(runs, [(1.014, 1.021)]) == 2  # the burst of 3 partly away
    gaps = [[10.0, 0.006]]  # the reference woke at 10 s, 6 ms late
    assert host_stalled(gaps, 9.99, 10.02) and host_stalled(gaps, 9.9, 9.995)
    assert not host_stalled(gaps, 10.001, 10.1) and not host_stalled(gaps, 9.9, 9.99)


def _traced_composed_run(tmp_path, monkeypatch, domain: int, compose: str):
    """A traced real-time run of 400 periods or more with ``compose``; the exit codes,
    the controller's last ``/diagnostics`` values (once ``handoff`` is among them), the
    nodes' traces and the plant's timing."""
    from diagnostic_msgs.msg import DiagnosticArray

    from mmtla_control.nodes import trace

    traces = tmp_path / "traces"
    traces.mkdir()
    monkeypatch.setenv(trace.ENV, str(traces))
    loop, timing = _timing_loop(tmp_path, domain, compose=compose)
    status: dict[str, str] = {}

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.name == "/trms/controller":
                status.update({kv.key: kv.value for kv in st.values})

    loop.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    try:
        loop.start()
        _wait(loop, timing, lambda: len(timing) >= 400 and "handoff" in status,
              time.monotonic() + 60.0)
    finally:
        codes = loop.close()
    return codes, status, trace.load_traces(traces), timing


def test_composed_in_real_time_the_ekf_hands_each_estimate_to_the_controller(
        tmp_path, monkeypatch):
    """``ekf_controller`` in real time: the controller takes every estimate from the EKF
    by a call inside the EKF's callback, before the estimate is published (traces:
    the controller has each step's estimate before the EKF's publication of it, as
    many estimates as the EKF made, no hop between them), says so on /diagnostics
    (``handoff``), and no command is lost between the two nodes."""
    from mmtla_control.nodes import trace

    codes, status, tr, _timing = _traced_composed_run(tmp_path, monkeypatch,
                                                     180 + os.getpid() % 20, "path")
    assert all(c == 0 for c in codes.values()), codes
    assert status["handoff"] == "True", status
    assert {"plant", "ekf", "controller"} <= set(tr), sorted(tr)
    taken = trace._series(tr, "controller", "in:state_estimate")
    published = trace._series(tr, "ekf", "out:state_estimate")
    # every estimate the EKF made (it skips samples only when late: 400 were sent)
    assert len(taken) == len(published) > 100, (len(taken), len(published))
    assert np.all(taken <= published)  # computed before it was published
    path = trace.critical_path(tr, DT)
    done = np.isfinite(path["latency"])
    assert done.sum() > 100
    assert np.all(path["EKF -> controller"][done] == 0.0)
    m = trace.attribute_misses(path, DT)
    assert m["lost_at"]["estimate never reached the controller"] == 0, m


def test_composed_with_the_plant_in_real_time_sample_and_command_are_handed_on(
        tmp_path, monkeypatch):
    """``plant_loop`` in real time: the EKF takes each newest sample from the plant by a
    call before the plant publishes it, and the plant takes each command from the
    controller before the controller publishes it (traces: every sample the EKF took
    and every command the plant took came before its publication, no delivery hop on
    the path), and no command is lost between the controller and the plant; the
    plant's latency is then the computation alone, well within the period."""
    from mmtla_control.nodes import trace

    codes, status, tr, timing = _traced_composed_run(tmp_path, monkeypatch,
                                                     140 + os.getpid() % 20, "rig")
    assert codes == {"plant_loop": 0, "bank": 0, "weights": 0}, codes
    assert status["handoff"] == "True", status
    assert {"plant", "ekf", "controller"} <= set(tr), sorted(tr)
    by_step = {key: trace._by_step(tr, node, key, DT) for node, key in (
        ("plant", "out:encoders"), ("ekf", "in:encoders"), ("controller", "out:cmd"),
        ("plant", "in:cmd"))}
    took, sent = by_step["in:encoders"], by_step["out:encoders"]
    assert len(took) > 100 and set(took) <= set(sent), (len(took), len(sent))
    assert all(took[k] <= sent[k] for k in took)  # handed over before its publication
    cmd_in, cmd_out = by_step["in:cmd"], by_step["out:cmd"]
    assert set(cmd_in) == set(cmd_out) and len(cmd_in) > 100  # none lost between them
    assert all(cmd_in[k] <= cmd_out[k] for k in cmd_in)
    path = trace.critical_path(tr, DT)
    done = np.isfinite(path["latency"])
    assert done.sum() > 100
    for hop in ("sample -> EKF", "EKF -> controller", "controller -> plant"):
        assert np.all(path[hop][done] == 0.0), hop
    # the computation alone: EKF, bank-free control law, a few tenths of a millisecond
    # on the 2-core VM; half the period leaves room for a loaded host's preemptions
    lat = np.array([a - s for _, s, a in timing if np.isfinite(a)])
    assert lat.size > 300 and np.median(lat) < DT / 2, np.median(lat)
