"""The five-node TRMS loop in lockstep equals the in-process simulation."""

import os
import time

import numpy as np
import pytest
from rosproc import NodeProcesses, ros_env

rclpy = pytest.importorskip("rclpy")

STEPS = 300


def _in_process(scheme_name: str) -> np.ndarray:
    from mmtla_control.core.loop import simulate_mimo
    from mmtla_control.mimo_runner import build_parts
    from mmtla_control.scenario import resolve_scenario
    from mmtla_control.scenario_mimo import load_mimo_scenario
    from trms_sim import make_plant

    scn = load_mimo_scenario(resolve_scenario("trms_step"))
    spec = {s.name: s for s in scn.schemes}[scheme_name]
    parts = build_parts(scn, spec)
    res = simulate_mimo(make_plant(scn, "thesis"), parts.scheme, parts.controller,
                        parts.reference, parts.order, STEPS * scn.control_period,
                        scn.control_period, parts.observer, "nominal", parts.nominal,
                        record_every=1, freeze_when_saturated=scn.freeze_when_saturated,
                        outputs=parts.outputs)
    return res.u


@pytest.mark.parametrize("scheme", ["mmtla", "single"])
def test_lockstep_five_node_loop_equals_in_process(scheme):
    domain = 20 + 2 * (os.getpid() % 30) + (0 if scheme == "mmtla" else 1)
    os.environ.update({k: v for k, v in ros_env(domain).items()
                       if k.startswith("ROS_")})
    ns = "/trms"
    procs = NodeProcesses(domain, ns, {"scenario": "trms_step", "scheme": scheme})
    procs.start("plant", "trms-plant", {"horizon_steps": str(STEPS)})
    for name, exe in (("ekf", "mmtla-ekf"), ("bank", "mmtla-bank"),
                      ("weights", "mmtla-weights"), ("controller", "mmtla-controller")):
        procs.start(name, exe)
    from rclpy.context import Context
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from mmtla_control import messages as msgs
    from mmtla_control.nodes.common import lockstep_qos

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("test_observer", namespace=ns, context=ctx)
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    cmds: dict[int, np.ndarray] = {}

    def on_cmd(msg):
        f = msgs.unpack(msg, [("step", 1), ("u", 2), ("saturated", 1)])
        cmds[int(f["step"][0])] = f["u"].copy()

    node.create_subscription(Float64MultiArray, "cmd", on_cmd, lockstep_qos())
    try:
        # wait for the graph, not a fixed sleep
        need = {"encoders": 1, "state_estimate": 2, "bank/estimates": 1, "theta_s": 1,
                "cmd": 4}
        client = node.create_client(Trigger, "start")
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            assert not procs.dead(), f"node died during start-up: {procs.dead()}"
            ex.spin_once(timeout_sec=0.05)
            ready = all(node.count_subscribers(f"{ns}/{t}") >= n for t, n in need.items())
            if ready and client.service_is_ready():
                break
        else:
            pytest.fail("graph not ready within 60 s")
        fut = client.call_async(Trigger.Request())
        while not fut.done():
            ex.spin_once(timeout_sec=0.05)
        assert fut.result().success
        deadline = time.monotonic() + 60.0
        while len(cmds) < STEPS and time.monotonic() < deadline:
            assert not procs.dead(), f"node died: {procs.dead()}"
            ex.spin_once(timeout_sec=0.05)
        assert sorted(cmds) == list(range(STEPS)), f"got {len(cmds)} of {STEPS} commands"
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = procs.stop()
    assert all(c == 0 for c in codes.values()), codes
    u_nodes = np.array([cmds[k] for k in range(STEPS)])
    u_ref = _in_process(scheme)
    np.testing.assert_allclose(u_nodes, u_ref, rtol=0, atol=1e-9)
