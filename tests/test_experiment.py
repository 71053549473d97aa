"""mmtla-experiment end to end: processes, bag, scoring from the bag, exit codes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosproc import ros_env

pytest.importorskip("rclpy")

BIN = Path(sys.executable).parent
HORIZON = 0.5


def _in_process_metrics(scheme):
    from mmtla_control.core.loop import simulate_mimo
    from mmtla_control.core.metrics import tracking_metrics
    from mmtla_control.mimo_runner import build_parts
    from mmtla_control.scenario import resolve_scenario
    from mmtla_control.scenario_mimo import load_mimo_scenario
    from trms_sim import make_plant

    scn = load_mimo_scenario(resolve_scenario("trms_step"))
    parts = build_parts(scn, {s.name: s for s in scn.schemes}[scheme])
    res = simulate_mimo(make_plant(scn, "thesis"), parts.scheme, parts.controller,
                        parts.reference, parts.order, HORIZON, scn.control_period,
                        parts.observer, "nominal", parts.nominal, record_every=1,
                        freeze_when_saturated=scn.freeze_when_saturated, outputs=parts.outputs)
    return {o: tracking_metrics(res.t, res.y[:, i], res.yd[:, i, 0], res.u[:, i],
                                band=scn.band, step=True)
            for i, o in enumerate(scn.outputs)}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_experiment_records_every_topic_and_scores_like_the_in_process_run(tmp_path, storage):
    domain = 30 + 2 * (os.getpid() % 20) + (0 if storage == "mcap" else 1)
    out = tmp_path / "exp"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "mmtla", "--out", str(out), "--horizon", str(HORIZON),
         "--storage", storage, "--no-progress"],
        env=ros_env(domain), capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bag = out / "mmtla" / "bag"
    assert (bag / "metadata.yaml").exists()
    from mmtla_control.tools.score import read_bag, score_bag

    b = read_bag(bag)
    steps = int(round(HORIZON / 1e-3))
    for topic in ("encoders", "debug/true_state", "state_estimate", "bank/estimates",
                  "bank/errors", "theta_s", "cmd", "reference"):
        assert len(b[topic]["t"]) == steps, (topic, len(b[topic]["t"]))
    ours = score_bag(bag)
    ref = _in_process_metrics("mmtla")
    for o in ("pitch", "yaw"):
        for k in ("rmse", "ise", "iae", "tv", "ce", "mp"):
            assert ours[o][k] == pytest.approx(ref[o][k], rel=1e-9, abs=1e-12), (o, k)
    rows = json.loads((out / "metrics.json").read_text())
    assert {r["output"] for r in rows} == {"pitch", "yaw"}
    assert (out / "report.md").exists() and (out / "mmtla" / "tracking.png").exists()
    # rescoring the bag with the CLI gives the same figures
    again = subprocess.run([str(BIN / "mmtla-score"), str(bag)], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 0 and f"rmse={ours['pitch']['rmse']:.4g}" in again.stdout


def test_experiment_refuses_a_non_empty_output_directory(tmp_path):
    (tmp_path / "mmtla").mkdir()
    (tmp_path / "mmtla" / "old").write_text("keep me")
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "mmtla", "--out", str(tmp_path), "--horizon", "0.1", "--no-progress"],
        env=ros_env(77), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3
    assert "not empty" in proc.stderr
    assert (tmp_path / "mmtla" / "old").read_text() == "keep me"


def test_replaying_a_bag_into_a_fresh_ekf_reproduces_the_recorded_estimates(tmp_path):
    """Record a run, then drive a lone EKF node from the bag's encoders and commands."""
    import time

    from rosproc import NodeProcesses

    from mmtla_control.tools.score import read_bag

    domain = 70 + os.getpid() % 20
    out = tmp_path / "exp"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "single", "--out", str(out), "--horizon", "0.3", "--no-progress"],
        env=ros_env(domain), capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    bag = out / "single" / "bag"
    recorded = read_bag(bag)["state_estimate"]["data"]
    # a fresh EKF under another namespace, fed by the replay
    ns = "/replayed"
    procs = NodeProcesses(domain, ns, {"scenario": "trms_step", "scheme": "single"})
    procs.start("ekf", "mmtla-ekf")
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    from mmtla_control import messages as msgs
    from mmtla_control.nodes.common import record_qos

    os.environ.update({k: v for k, v in ros_env(domain).items() if k.startswith("ROS_")})
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("replay_observer", namespace=ns, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = {}

    def on_est(m):
        f = msgs.unpack(m, [("step", 1), ("xhat", 6)])
        got[int(f["step"][0])] = np.concatenate([f["step"], f["xhat"]])

    node.create_subscription(Float64MultiArray, "state_estimate", on_est, record_qos())
    rep = subprocess.Popen([str(BIN / "mmtla-replay"), str(bag), "--topics", "encoders,cmd",
                            "--namespace", ns, "--rate", "5"], env=ros_env(domain),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while len(got) < len(recorded) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert rep.wait(60) == 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = procs.stop()
    assert codes == {"ekf": 0}
    replayed = np.array([got[k] for k in sorted(got)])
    assert replayed.shape == recorded.shape
    np.testing.assert_allclose(replayed, recorded, rtol=0, atol=1e-12)
