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
    from mmtla_control.nodes.common import lockstep_qos, record_qos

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
        from mmtla_control.nodes.common import call_start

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
    after = [f for t, f in applied if t > t_last + timeout + 0.05]
    assert during and after
    # while commands flow the held command is applied ...
    share = np.mean([np.allclose(f["u"], [1.0, 0.5]) for f in during])
    assert share > 0.8, (share, len(during), gaps)  # a loaded machine may delay a few
    # ... and once they stop, the watchdog applies zero volts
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
