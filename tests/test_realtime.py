"""Real-time mode: the plant holds the last command and its watchdog applies zero volts."""

import itertools
import os
import time

import numpy as np
import pytest
from rosproc import NodeProcesses, ros_env

rclpy = pytest.importorskip("rclpy")


def test_watchdog_applies_zero_volts_when_commands_stop():
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from mmtla_control import messages as msgs
    from mmtla_control.nodes.topics import lockstep_qos, record_qos

    domain = 100 + os.getpid() % 20
    timeout = 0.05
    procs = NodeProcesses(domain, "/rt", {"scenario": "trms_step"})
    procs.start("plant", "trms-plant", {"mode": "realtime", "horizon_steps": "2500",
                                        "watchdog_timeout": str(timeout)})
    os.environ.update({k: v for k, v in ros_env(domain).items() if k.startswith("ROS_")})
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("rt_test", namespace="/rt", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    applied = []
    node.create_subscription(
        Float64MultiArray, "debug/applied",
        lambda m: applied.append((time.monotonic(),
                                  msgs.unpack(m, [("step", 1), ("u", 2), ("watchdog", 1)]))),
        record_qos())
    pub = node.create_publisher(Float64MultiArray, "cmd", lockstep_qos())
    try:
        client = node.create_client(Trigger, "start")
        deadline = time.monotonic() + 60
        while not (client.service_is_ready() and pub.get_subscription_count() >= 1):
            assert not procs.dead() and time.monotonic() < deadline
            ex.spin_once(timeout_sec=0.05)
        from mmtla_control.nodes.start_service import call_start

        call_start(client, lambda: ex.spin_once(timeout_sec=0.01), lambda: len(applied) > 0)
        t_first = time.monotonic()
        sent = []
        while time.monotonic() - t_first < 0.8:  # commands at about 200 Hz or more
            pub.publish(msgs.pack([("step", [0]), ("u", [1.0, 0.5]), ("saturated", [0.0])]))
            sent.append(time.monotonic())
            ex.spin_once(timeout_sec=0.005)
        t_last = time.monotonic()
        while time.monotonic() - t_last < 0.8:
            ex.spin_once(timeout_sec=0.01)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = procs.stop()
    assert codes == {"plant": 0}
    assert len(applied) > 100
    # periods while commands flowed, leaving out those near a stall of this process's own
    # publishing longer than half the timeout (there the watchdog may rightly trip; the
    # plant's messages of that time arrive here in a burst after it)
    gaps = [(a, b) for a, b in itertools.pairwise(sent) if b - a > 0.5 * timeout]
    during = [f for t, f in applied if t_first + 0.2 < t < t_last
              and not any(a < t < b + 4 * timeout for a, b in gaps)]
    # the periods after the last one the plant held the command in, by the plant's steps
    # (not by their arrival here, which a loaded observer may delay past the stop)
    by_step = sorted(((int(f["step"][0]), f) for _, f in applied), key=lambda kf: kf[0])
    last_held = max(k for k, f in by_step if np.allclose(f["u"], [1.0, 0.5]))
    after = [f for k, f in by_step if k > last_held]
    assert during and after
    # while commands flow the held command is applied ...
    share = np.mean([np.allclose(f["u"], [1.0, 0.5]) for f in during])
    assert share > 0.8, (share, len(during), gaps)  # a loaded machine may delay a few
    # ... and once they stop, the watchdog applies zero volts, to the end
    assert all(np.allclose(f["u"], 0.0) and f["watchdog"][0] == 1.0 for f in after)


def test_realtime_stats_match_hand_computed_figures():
    from mmtla_control.nodes.plant_node import RealtimeStats

    st = RealtimeStats(keep=1000)
    assert np.isnan(st.summary()["latency_p50_ms"])  # nothing timed yet: no figure
    for ms in range(1, 101):  # 1 .. 100 ms
        st.add(ms * 1e-3)
    st.periods, st.missed = 200, 3
    s = st.summary()
    assert s["latency_p50_ms"] == pytest.approx(50.5)  # numpy's linear interpolation
    assert s["latency_p99_ms"] == pytest.approx(99.01)
    assert s["latency_max_ms"] == pytest.approx(100.0)
    assert (s["commands_timed"], s["periods"], s["missed_periods"]) == (100, 200, 3)


# -- the real-time process settings of the nodes (MMTLA_CPUS, MMTLA_CPU_DMA_LATENCY) --


def test_parse_cpus_reads_taskset_lists_and_refuses_bad_ones():
    from mmtla_control.nodes.process import parse_cpus

    assert parse_cpus("0", {0, 1}) == {0}
    assert parse_cpus("0,1", {0, 1}) == {0, 1}
    assert parse_cpus(" 1-3 ", {0, 1, 2, 3}) == {1, 2, 3}
    assert parse_cpus("0,2-3", {0, 1, 2, 3}) == {0, 2, 3}
    for bad, why in (("", "expected CPU numbers"), ("x", "expected CPU numbers"),
                     ("0,", "expected CPU numbers"), ("-1", "expected CPU numbers"),
                     ("3-1", "runs backwards"), ("2", "not available")):
        with pytest.raises(ValueError, match=why):
            parse_cpus(bad, {0, 1})


def _start_weights(env_extra: dict[str, str], domain: int):
    import subprocess
    import sys
    from pathlib import Path

    env = {**ros_env(domain), **env_extra}
    return subprocess.Popen([str(Path(sys.executable).parent / "mmtla-weights"),
                             "--ros-args", "-r", "__ns:=/rtset"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _threads_when_up(p, at_least: int = 3) -> list[str]:
    """The thread ids of process ``p`` once rclpy's DDS threads are there."""
    deadline = time.monotonic() + 30
    tasks: list[str] = []
    while time.monotonic() < deadline and len(tasks) < at_least:
        assert p.poll() is None, p.stdout.read() if p.stdout else ""
        tasks = os.listdir(f"/proc/{p.pid}/task")
        time.sleep(0.2)
    assert len(tasks) >= at_least, tasks
    return tasks


def _until(p, ok, timeout: float = 30.0):
    """Poll ``ok()`` (the node process ``p`` running) until it holds or the time is up;
    its last value. A node starts in 1-2 s on an idle machine, far longer on a loaded
    one, so the tests wait for the condition, not a fixed time."""
    deadline = time.monotonic() + timeout
    while True:
        assert p.poll() is None, p.stdout.read() if p.stdout else ""
        got = ok()
        if got or time.monotonic() > deadline:
            return got
        time.sleep(0.2)


def _stop(p) -> None:
    if p.poll() is None:
        p.terminate()
        p.wait(timeout=15)


def test_mmtla_cpus_pins_every_thread_of_a_node():
    """MMTLA_CPUS: every thread, the DDS threads created by rclpy.init and the node
    included, may run on the CPUs given and only there."""
    cpu = min(os.sched_getaffinity(0))
    p = _start_weights({"MMTLA_CPUS": str(cpu)}, 120 + os.getpid() % 20)
    try:
        _threads_when_up(p)

        def unpinned() -> dict[str, set[int]]:
            out = {}
            for tid in os.listdir(f"/proc/{p.pid}/task"):
                try:
                    cpus = os.sched_getaffinity(int(tid))
                except OSError:  # a thread that ended meanwhile
                    continue
                if cpus != {cpu}:
                    out[tid] = cpus
            return out

        assert _until(p, lambda: not unpinned()), unpinned()
    finally:
        _stop(p)


@pytest.mark.parametrize("value,why", [("x", "expected CPU numbers"),
                                       ("4096", "not available")])
def test_mmtla_cpus_refuses_a_bad_list_with_the_reason(value, why):
    p = _start_weights({"MMTLA_CPUS": value}, 120 + os.getpid() % 20)
    out, _ = p.communicate(timeout=60)
    assert p.returncode != 0 and "MMTLA_CPUS" in out and why in out, out


def test_mmtla_cpu_dma_latency_holds_the_pm_qos_request_while_the_node_runs():
    """MMTLA_CPU_DMA_LATENCY=0: the node holds /dev/cpu_dma_latency open with 0 written
    (the kernel's effective request, read back from the file, is 0 while it runs);
    without the permission it says so and runs."""
    import struct

    dev = "/dev/cpu_dma_latency"
    p = _start_weights({"MMTLA_CPU_DMA_LATENCY": "0"}, 120 + os.getpid() % 20)
    try:
        _threads_when_up(p)

        def held() -> list[str]:
            out = []
            for fd in os.listdir(f"/proc/{p.pid}/fd"):
                try:
                    out.append(os.readlink(f"/proc/{p.pid}/fd/{fd}"))
                except OSError:  # closed meanwhile
                    pass
            return out

        if os.access(dev, os.W_OK):
            _until(p, lambda: dev in held())
            fds = held()
            assert dev in fds, fds
            with open(dev, "rb") as f:
                assert struct.unpack("i", f.read(4))[0] == 0
        else:
            assert dev not in held()
            _stop(p)
            assert "MMTLA_CPU_DMA_LATENCY=0: not available" in p.stdout.read()
    finally:
        _stop(p)


def test_mmtla_cpu_dma_latency_refuses_a_bad_value():
    p = _start_weights({"MMTLA_CPU_DMA_LATENCY": "-1"}, 120 + os.getpid() % 20)
    out, _ = p.communicate(timeout=60)
    assert p.returncode != 0 and "MMTLA_CPU_DMA_LATENCY must be an integer 0-10000" in out


def test_a_real_time_loop_started_by_hand_runs_after_mmtla_start(tmp_path):
    """The README's by-hand real-time run: the five nodes started as a user starts them
    (every node in real-time mode, the process settings of the real-time configuration,
    the plant, the EKF and the controller in one process, ``trms-plant-loop``), the run
    started with ``mmtla-start``, which waits for the loop to match (called with that
    process alone it starts nothing and names what is missing, exit 2): commands come
    from the controller at the plant's rate, with no watchdog trip at the start, a second
    ``mmtla-start`` is refused (exit 1, the plant's reason), a wrong service name gives
    exit 2, and every node stops on SIGINT with exit code 0 and no traceback."""
    import subprocess
    import sys
    from pathlib import Path

    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rosproc import scenario_variant
    from std_msgs.msg import Float64MultiArray

    from mmtla_control.nodes.topics import record_qos

    domain = 140 + os.getpid() % 20
    cpus = sorted(os.sched_getaffinity(0))
    path_cpu, second_cpu = str(cpus[0]), str(cpus[-1])
    scn = scenario_variant("trms_step", tmp_path, name="trms_step_by_hand", horizon=20.0,
                           control_period=0.005)
    procs = NodeProcesses(domain, "/byhand", {"scenario": str(scn), "scheme": "mmtla",
                                              "mode": "realtime"})  # every node real time
    procs.start("plant_loop", "trms-plant-loop", {},
                env={"MMTLA_CPUS": path_cpu, "MMTLA_CPU_DMA_LATENCY": "0"})
    env = ros_env(domain)
    start = [str(Path(sys.executable).parent / "mmtla-start")]
    # the rig alone: its service is there, the bank and weights are not: nothing starts
    try:
        early = subprocess.run(start + ["/byhand/start", "--timeout", "20"], env=env,
                               capture_output=True, text=True, timeout=60)
    except BaseException:
        procs.stop()  # the plant is not left running
        raise
    if not (early.returncode == 2 and "the loop is not ready" in early.stderr
            and "/byhand/estimator_bank" in early.stderr):
        procs.stop()  # about to fail: the plant is not left running
    assert early.returncode == 2 and "the loop is not ready" in early.stderr, early.stderr
    assert "/byhand/estimator_bank" in early.stderr  # what is missing is named
    assert "/byhand/controller:" not in early.stderr  # it is there, in the rig's process
    for name, exe, cpu in (("bank", "mmtla-bank", second_cpu),
                           ("weights", "mmtla-weights", second_cpu)):
        procs.start(name, exe, env={"MMTLA_CPUS": cpu})
    os.environ.update({k: v for k, v in env.items() if k.startswith("ROS_")})
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("by_hand_observer", namespace="/byhand", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    seen: list[tuple[float, int]] = []  # (arrival here, the command's step)
    node.create_subscription(Float64MultiArray, "cmd",
                             lambda m: seen.append((time.monotonic(), int(m.data[0]))),
                             record_qos())
    # what the plant applied: (step, watchdog tripped, a command held)
    applied: list[tuple[int, bool, bool]] = []
    node.create_subscription(
        Float64MultiArray, "debug/applied",
        lambda m: applied.append((int(m.data[0]), m.data[-1] > 0, any(m.data[1:-1]))),
        record_qos())
    try:
        wrong = subprocess.run(start + ["/byhand/no_such_start", "--timeout", "1"], env=env,
                               capture_output=True, text=True, timeout=60)
        assert wrong.returncode == 2 and "no service /byhand/no_such_start" in wrong.stderr
        first = subprocess.run(start + ["/byhand/start", "--timeout", "60"], env=env,
                               capture_output=True, text=True, timeout=120)
        assert first.returncode == 0, first.stdout + first.stderr
        assert "running 4000 steps" in first.stdout
        deadline = time.monotonic() + 60
        while not (seen and seen[-1][1] >= 1200) and time.monotonic() < deadline:
            assert not procs.dead(), procs.dead()
            ex.spin_once(timeout_sec=0.02)
        assert seen and seen[-1][1] >= 1200, seen[-3:]  # commands flowing
        # the commands follow the plant's 200 Hz grid in real time: their steps against
        # their arrival here, over 5 s past the first second (a step the loop missed on a
        # loaded machine lowers no figure; this observer's own lag is a small part of 5 s)
        t_a, s_a = next((t, k) for t, k in seen if k >= 200)
        t_b, s_b = seen[-1]
        rate = (s_b - s_a) / (t_b - t_a)
        assert 150 < rate < 260, rate
        # waited for the loop: the controller answered from the first samples on, well
        # within the watchdog's timeout (unmatched links would take seconds), and the
        # plant did not trip on an empty start
        assert min(k for _, k in seen) <= 2, sorted(k for _, k in seen)[:5]
        first_cmd = min(k for k, trip, held in applied if held and not trip)
        early = [k for k, trip, _ in applied if trip and k < first_cmd]
        assert not early, (first_cmd, early[:10])  # no trip before the first command
        again = subprocess.run(start + ["/byhand/start"], env=env, capture_output=True,
                               text=True, timeout=60)
        assert again.returncode == 1 and "already running" in again.stderr, again.stderr
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = procs.stop()
    assert codes == dict.fromkeys(("plant_loop", "bank", "weights"), 0), codes
    for name in codes:  # stopped mid-run, between and inside callbacks: no traceback
        out = procs.output(name)
        assert "Traceback" not in out and "Exception in" not in out, (name, out[-2000:])
