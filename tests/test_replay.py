"""``mmtla-replay`` as ``ros2 bag play``: a bag drives a fresh node to the recorded
result; ``--clock``, ``--start-offset`` and ``--remap``; readiness by DDS matching and
delivery acknowledged before it leaves."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from bagcheck import check_bag
from rosproc import NodeProcesses, ros_env

pytest.importorskip("rclpy")

BIN = Path(sys.executable).parent
HORIZON = 0.3
DT = 1e-3


def _domain(k: int) -> int:
    return 150 + 4 * (os.getpid() % 10) + k


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A recorded TRMS run of the single-model scheme (0.3 s)."""
    out = tmp_path_factory.mktemp("replay") / "exp"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "single", "--out", str(out), "--horizon", str(HORIZON), "--no-progress"],
        env=ros_env(_domain(0)), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    path = out / "single" / "bag"
    check_bag(path, t_end=HORIZON)
    return path


class _Observer:
    """An rclpy node of the test's own, on its own context, that collects messages."""

    def __init__(self, domain: int, namespace: str = "/") -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        os.environ.update({k: v for k, v in ros_env(domain).items() if k.startswith("ROS_")})
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("replay_observer", namespace=namespace, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def subscribe(self, msg_type, topic: str, callback) -> None:
        from mmtla_control.nodes.topics import record_qos

        self.node.create_subscription(msg_type, topic, callback, record_qos())

    def spin_until(self, done, proc: subprocess.Popen, timeout: float = 120.0) -> None:
        """Spin until ``done()`` and the replay has exited (or the timeout)."""
        deadline = time.monotonic() + timeout
        while not (done() and proc.poll() is not None) and time.monotonic() < deadline:
            self.ex.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def test_replaying_a_bag_into_a_fresh_ekf_reproduces_the_recorded_estimates(bag):
    """Drive a lone EKF node from the bag's encoders and commands. The replay starts
    publishing once the EKF's subscriptions have matched it (its /diagnostics) and leaves
    once the EKF has acknowledged every message, so a loaded machine only slows it."""
    from std_msgs.msg import Float64MultiArray

    from mmtla_control import messages as msgs
    from mmtla_control.tools.score import read_bag

    recorded = read_bag(bag)["state_estimate"]["data"]
    domain = _domain(1)
    ns = "/replayed"
    procs = NodeProcesses(domain, ns, {"scenario": "trms_step", "scheme": "single"})
    procs.start("ekf", "mmtla-ekf")
    obs = _Observer(domain, ns)
    got = {}

    def on_est(m):
        f = msgs.unpack(m, [("step", 1), ("xhat", 6)])
        got[int(f["step"][0])] = np.concatenate([f["step"], f["xhat"]])

    obs.subscribe(Float64MultiArray, "state_estimate", on_est)
    rep = subprocess.Popen([str(BIN / "mmtla-replay"), str(bag), "--topics", "encoders,cmd",
                            "--namespace", ns, "--rate", "5", "--timeout", "120"],
                           env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        obs.spin_until(lambda: len(got) >= len(recorded), rep)
        assert rep.wait(5) == 0, rep.stderr.read().decode()
    finally:
        obs.close()
        codes = procs.stop()
        if rep.poll() is None:
            rep.kill()
    assert codes == {"ekf": 0}
    replayed = np.array([got[k] for k in sorted(got)])
    assert replayed.shape == recorded.shape
    np.testing.assert_allclose(replayed, recorded, rtol=0, atol=1e-12)


def test_replay_publishes_the_bags_clock_from_an_offset_under_a_remapped_name(bag):
    """``--clock 100 --start-offset 0.1 --remap encoders:=/moved/encoders``: the encoders
    arrive on the new name from the step at 0.1 s on, with their recorded stamps, and
    ``/clock`` (remapped by a ROS rule) carries the bag's time from 0.1 s to its end,
    never going back."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from mmtla_control.tools.score import read_bag

    rec = read_bag(bag)["encoders"]
    domain = _domain(2)
    obs = _Observer(domain)
    stamps, clock = [], []
    obs.subscribe(JointState, "/moved/encoders",
                  lambda m: stamps.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec))
    obs.subscribe(Clock, "/moved/clock",
                  lambda m: clock.append(m.clock.sec + 1e-9 * m.clock.nanosec))
    rep = subprocess.Popen([str(BIN / "mmtla-replay"), str(bag), "--topics", "encoders",
                            "--clock", "100", "--start-offset", "0.1",
                            "--remap", "encoders:=/moved/encoders", "--timeout", "120",
                            "--ros-args", "-r", "/clock:=/moved/clock"],
                           env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    want = rec["t"][rec["t"] >= 0.1 - 1e-9]
    try:
        obs.spin_until(lambda: len(stamps) >= len(want) and clock
                       and clock[-1] >= want[-1] - 1e-9, rep)
        assert rep.wait(5) == 0, rep.stderr.read().decode()
    finally:
        obs.close()
        if rep.poll() is None:
            rep.kill()
    np.testing.assert_allclose(stamps, want, rtol=0, atol=1e-9)
    assert want[0] == pytest.approx(0.1, abs=1e-9)
    c = np.array(clock)
    assert np.all(np.diff(c) >= 0), "the clock went back"
    assert c[0] == pytest.approx(0.1, abs=1e-9) and c[-1] == pytest.approx(want[-1], abs=1e-9)
    # 0.2 s of bag at rate 1 is at least 0.2 s of wall time: about 20 ticks at 100 Hz
    assert len(c) >= 10, len(c)


@pytest.mark.parametrize("args,code,says", [
    (["--remap", "encoders"], 2, "expected FROM:=TO"),
    (["--start-offset", "5"], 2, "past the bag's end"),
    (["--clock", "0"], 2, "--clock must be > 0"),
    (["--topics", "encoders", "--timeout", "1"], 3, "graph shows 0 of 1 subscriptions"),
])
def test_replay_refuses_bad_arguments_and_says_what_it_waited_for(bag, args, code, says):
    p = subprocess.run([str(BIN / "mmtla-replay"), str(bag), *args], env=ros_env(_domain(3)),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == code and says in p.stderr, (p.returncode, p.stderr)


def test_own_arguments_of_the_form_from_to_stay_outside_the_ros_arguments():
    from mmtla_control.tools.replay import parse_remaps, split_ros_args

    own, ros = split_ros_args(["bag", "--remap", "a:=/b", "--ros-args", "-r", "/clock:=/c",
                               "--", "--rate", "2"])
    assert own == ["bag", "--remap", "a:=/b", "--rate", "2"]
    assert ros == ["--ros-args", "-r", "/clock:=/c", "--"]
    assert parse_remaps(["a:=/b", "/x/cmd:=/y/cmd"]) == {"a": "/b", "/x/cmd": "/y/cmd"}
    with pytest.raises(ValueError, match="'a:/b': expected FROM:=TO"):
        parse_remaps(["a:/b"])
