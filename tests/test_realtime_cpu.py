"""The loop's per-step message fast paths and the benchmark's CPU and steal accounting.

The real-time loop's nodes pack their per-step messages with
:meth:`ArrayCodec.encode_flat` (one ``struct`` call) instead of :func:`pack_raw`: the bytes
on the wire must be the same, bit for bit, so a recorded bag and a lockstep run do not
change. ``scripts/bench_realtime.py`` reads each node's CPU time from ``/proc/<pid>/stat``
and the host's steal from ``/proc/stat``: checked against CPU time this process burns.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mmtla_control import messages as msgs
from mmtla_control.nodes.topics import cmd_codec, unpack_cmd

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_realtime",
                                                  ROOT / "scripts" / "bench_realtime.py")
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(ROOT / "tests"))
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("topic,sizes", [
    ("cmd", {"u": 2}), ("state_estimate", {"xhat": 6}), ("reference", {"yd": 6}),
    ("true_state", {"x": 6, "theta": 16}), ("applied", {"u": 2}),
    ("theta_s", {"theta_s": 16, "w": 4})])
def test_encode_flat_is_pack_raw_bit_for_bit(topic, sizes):
    rng = np.random.default_rng(17)
    lay = msgs.layout(topic, **sizes)
    c = msgs.codec(lay)
    specials = [0.0, -0.0, 1e-310, -1e300, 2.5, 123456789.0]  # signed zero, subnormal
    for k in range(50):
        fields = [(lab, [float(k)] if lab == "step" else
                   rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8)) for lab, n in lay]
        fields[-1] = (fields[-1][0], np.resize(np.asarray(specials[k % 6:] + specials,
                                                          dtype=float), lay[-1][1]))
        flat = [v for _, a in fields for v in np.ravel(a).tolist()]
        raw = c.encode_flat(flat)
        assert raw == msgs.pack_raw(fields), f"{topic}: bytes differ at k = {k}"
        back = c.decode(raw)
        for lab, a in fields:
            np.testing.assert_array_equal(back[lab], np.ravel(a), err_msg=f"{topic} {lab}")


@pytest.mark.parametrize("t", [0.0, 0.005, 12.345, 1e6 + 0.999999999, 4999 * 0.005])
def test_clock_raw_is_the_serialized_clock(t):
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    assert msgs.clock_raw(t) == serialize_message(Clock(clock=msgs.stamp_of(t)))


def test_encode_flat_wrong_count_names_the_layout():
    c = msgs.codec(msgs.layout("cmd", u=2))
    with pytest.raises(msgs.MessageError, match="3 values for a layout of 4"):
        c.encode_flat([1.0, 0.1, 0.2])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("at", [0, 1, 3])
def test_decode_rejects_each_non_finite_value(bad, at):
    c = cmd_codec(2)
    vals = [7.0, 0.1, -0.2, 0.0]
    vals[at] = bad
    with pytest.raises(msgs.MessageError, match="NaN or Inf"):
        c.decode(c.encode_flat(vals))
    # large finite values whose sum overflows are finite data, not NaN or Inf
    big = c.decode(c.encode_flat([7.0, 1e308, 1e308, 0.0]))
    assert big["u"].tolist() == [1e308, 1e308]
    # ... on the general path (a message object) as on the fast one
    fields = [("step", [7.0]), ("u", [1e308, 1e308]), ("saturated", [0.0])]
    assert msgs.unpack(msgs.pack(fields), c.fields)["u"].tolist() == [1e308, 1e308]
    with pytest.raises(msgs.MessageError, match="NaN or Inf"):
        msgs.unpack(msgs.pack([("step", [7.0]), ("u", [bad, 0.0]), ("saturated", [0.0])]),
                    c.fields)


def test_joint_state_decode_rejects_non_finite():
    jc = msgs.JointStateCodec(["pitch", "yaw"])
    t, y = jc.decode(jc.encode([0.25, -1.5], 0.125))
    assert (t, y.tolist()) == (0.125, [0.25, -1.5])
    with pytest.raises(msgs.MessageError, match="NaN or Inf"):
        jc.decode(jc.encode([0.25, math.inf], 0.125))


def test_unpack_cmd_counts_a_rejected_command():
    class Node:
        rejected = 0

        def get_logger(self):
            class Log:
                def warn(self, text):
                    self.text = text
            return Log()

    node = Node()
    assert unpack_cmd(node, cmd_codec(2).encode_flat([3, 0.5, -0.5, 1.0]), 2)["u"].tolist() \
        == [0.5, -0.5]
    assert unpack_cmd(node, cmd_codec(2).encode_flat([3, math.nan, -0.5, 1.0]), 2) is None
    assert node.rejected == 1


def test_cpu_ticks_follow_cpu_burnt_by_this_process():
    bench = _bench()
    hz = os.sysconf("SC_CLK_TCK")
    before, t_cpu = bench.cpu_ticks(os.getpid()), time.process_time()
    end = time.process_time() + 0.4
    while time.process_time() < end:  # burn 0.4 s of CPU in this thread
        pass
    burnt = time.process_time() - t_cpu
    got = (bench.cpu_ticks(os.getpid()) - before) / hz
    # /proc/<pid>/stat counts in ticks: within two ticks of what the process measured
    assert abs(got - burnt) <= 2.0 / hz, f"/proc stat {got:.3f} s vs process_time {burnt:.3f}"
    assert bench.cpu_ticks(2**22 + 12345) is None  # no such process: None, no error
    total, steal = bench.host_ticks()
    assert total > 0 and (steal is None or 0 <= steal <= total)


def test_print_usage_per_period_and_steal(capsys):
    bench = _bench()
    hz = os.sysconf("SC_CLK_TCK")
    dt = 0.005
    # 10 s of the loop at 200 Hz: plant 1.2 s of CPU = 0.6 ms per period; steal 0.5 % of
    # the host's 20 s of CPU time (2 CPUs)
    first = (0.0, {"plant": 0, "ekf": 0, "gone": 0}, (0, 0))
    last = (10.0, {"plant": int(1.2 * hz), "ekf": int(0.5 * hz), "gone": None},
            (int(20 * hz), int(0.1 * hz)))
    cells = bench.print_usage({"first": first, "last": last}, dt)
    out = capsys.readouterr().out
    assert cells.startswith("0.600 / 0.250 / - / - / -"), cells
    assert cells.endswith("| 100 ms (0.5 %)"), cells
    assert "plant 0.600 ms (12.0 % of a core)" in out
    cells = bench.print_usage({"first": (0.0, {"plant": 0}, (0, None)),
                               "last": (10.0, {"plant": 0}, (int(20 * hz), None))}, dt)
    assert cells.endswith("| not reported")
    assert bench.print_usage({}, dt) == "- | -"


_FIRST_WARN = """
import inspect, sys
import rclpy
from rclpy.node import Node
from mmtla_control.nodes import plant_node, spin  # the modules a loop node has loaded
rclpy.init()

class Probe(Node):
    def trip(self):
        self.get_logger().warn("watchdog: the first warning of the run")

node = Probe("probe")
if sys.argv[1] == "warm":
    spin.warm_logging(node)
calls = 0
scan = inspect.getabsfile
def counted(*args, **kwargs):
    global calls
    calls += 1
    return scan(*args, **kwargs)
inspect.getabsfile = counted
node.trip()
print(calls)
"""


@pytest.mark.parametrize("mode", ["warm", "cold"])
def test_a_nodes_first_warning_does_not_scan_every_module_after_warm_logging(tmp_path, mode):
    """rclpy's logger locates its caller with ``inspect``, whose first use maps every
    loaded module to its file: the plant's first watchdog warning stopped its tick for
    18-42 ms (the first stall of a run then took 6-34 periods to recover). After
    :func:`spin.warm_logging` (what every node runs before spinning) the first warning
    maps none; without it (the control) it maps hundreds. A fresh process each: this
    one's ``inspect`` caches are warm already; a script file, as a node's module is (the
    caller of a ``-c`` script has no file to find and is looked up afresh each time)."""
    import subprocess

    script = tmp_path / "first_warning.py"
    script.write_text(_FIRST_WARN)
    out = subprocess.run([sys.executable, str(script), mode], capture_output=True,
                         text=True, timeout=120, env={**os.environ, "ROS_DOMAIN_ID": str(
                             200 + os.getpid() % 30), "ROS_AUTOMATIC_DISCOVERY_RANGE":
                             "LOCALHOST"})
    assert out.returncode == 0, out.stderr
    calls = int(out.stdout.split()[-1])
    if mode == "warm":
        assert calls == 0, calls
    else:
        assert calls > 100, calls
