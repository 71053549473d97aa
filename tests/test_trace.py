"""Per-hop timing (``nodes.trace``): the analysis against hand-computed traces, and the
tracer wrapping a node's callbacks and publishers."""

import json

import numpy as np
import pytest

from mmtla_control.nodes import trace

DT = 0.005


def synthetic(hops_ms: np.ndarray, late_ms: np.ndarray) -> dict:
    """Traces of a loop whose step k has the hop times ``hops_ms[k]`` (6 hops, ms) and
    whose sample k went out ``late_ms[k]`` after its grid time."""
    K = len(hops_ms)
    s = 10.0 + np.arange(K) * DT + late_ms * 1e-3
    h = hops_ms * 1e-3
    a = s + h[:, 0]
    b = a + h[:, 1]
    c = b + h[:, 2]
    th = c + h[:, 3]  # theta_s after the estimate by hop 3
    d = th + h[:, 4]
    e = d + h[:, 5]
    ns = "/trms/"
    return {"plant": {f"out:{ns}encoders": s, f"in:{ns}cmd": e, "out:/diagnostics": s[:2]},
            "ekf": {f"in:{ns}encoders": a, f"out:{ns}state_estimate": b},
            "controller": {f"in:{ns}state_estimate": c, f"in:{ns}theta_s": th,
                           f"out:{ns}cmd": d}}


def test_hops_sum_to_the_latency_and_misses_get_their_cause():
    K = 50
    hops = np.tile([0.2, 0.15, 0.3, 0.0, 0.2, 0.3], (K, 1))  # 1.15 ms a step
    late = np.zeros(K)
    hops[10, 2] = 6.0  # step 10: the estimate took 6 ms to reach the controller
    late[20] = 4.5     # step 20: the sample went out 4.5 ms late, the next on time
    hops[30, 3] = 2.0  # step 30: theta_s 2 ms after the estimate (no miss)
    path = trace.critical_path(synthetic(hops, late))
    np.testing.assert_allclose(sum(path[h] for h in trace.HOPS), path["latency"], atol=1e-12)
    np.testing.assert_allclose(path["latency"][0], 1.15e-3, atol=1e-12)
    np.testing.assert_allclose(path["EKF -> controller"][10], 6e-3, atol=1e-12)
    np.testing.assert_allclose(path["controller waits for theta_s"][30], 2e-3, atol=1e-12)
    m = trace.attribute_misses(path, DT)
    # 10: 6 ms + 0.85 ms > one period; 20: answered in 1.15 ms but only 0.5 ms were left
    assert m["steps"] == [10, 20]
    assert m["slow_loop"] == 1 and m["slow_by_hop"]["EKF -> controller"] == 1
    assert m["late_sample"] == 1 and m["periods"] == K - 1
    assert trace.attribute_misses(path, DT, first=15)["steps"] == [20]
    rows = {r[0]: r[1:] for r in trace.hop_table(path)}
    assert rows["latency"][0] == pytest.approx(1.15)
    assert rows["EKF -> controller"][2] == pytest.approx(6.0)


def test_the_controller_waiting_for_theta_s_is_its_own_hop():
    hops = np.tile([0.2, 0.15, 0.3, 0.0, 0.2, 0.3], (4, 1))
    tr = synthetic(hops, np.zeros(4))
    tr["controller"]["in:/trms/theta_s"] = tr["controller"]["in:/trms/state_estimate"] - 1e-3
    path = trace.critical_path(tr)  # theta_s first: no wait, the controller starts at x
    assert np.all(path["controller waits for theta_s"] == 0.0)
    np.testing.assert_allclose(path["controller"], 0.2e-3, atol=1e-12)


def test_a_missing_series_names_the_node_and_topic():
    tr = synthetic(np.zeros((3, 6)), np.zeros(3))
    del tr["ekf"]["out:/trms/state_estimate"]
    with pytest.raises(KeyError, match=r"ekf.*state_estimate"):
        trace.critical_path(tr)


def test_tracer_wraps_callbacks_and_publishers_and_dumps(tmp_path, monkeypatch):
    class Sub:
        topic_name = "/trms/encoders"

        def __init__(self):
            self.got = []
            self.callback = self.got.append

    class Pub:
        topic_name = "/trms/state_estimate"

        def __init__(self):
            self.sent = []

        def publish(self, msg):
            self.sent.append(msg)

    class Node:
        def __init__(self):
            self.subscriptions = [Sub()]
            self.publishers = [Pub()]

    node = Node()
    monkeypatch.setenv(trace.ENV, str(tmp_path))
    tr = trace.tracer_from_env()
    tr.install(node)
    node.subscriptions[0].callback(b"x")
    node.publishers[0].publish(b"y")
    node.publishers[0].publish(b"z")
    assert node.subscriptions[0].got == [b"x"] and node.publishers[0].sent == [b"y", b"z"]
    trace.dump_from_env(tr, "ekf")
    data = json.loads((tmp_path / "ekf.json").read_text())
    assert len(data["in:/trms/encoders"]) == 1 and len(data["out:/trms/state_estimate"]) == 2
    assert data["out:/trms/state_estimate"][0] <= data["out:/trms/state_estimate"][1]
    assert set(trace.load_traces(tmp_path)) == {"ekf"}
    monkeypatch.delenv(trace.ENV)
    assert trace.tracer_from_env() is None


def test_traced_node_processes_write_one_time_per_message(tmp_path, monkeypatch):
    """A short lockstep TRMS run with MMTLA_TRACE_DIR: every node writes its trace, one
    time per message of every loop topic, and the hops are causal (all >= 0)."""
    pytest.importorskip("rclpy")
    import os

    from test_nodes_lockstep import Loop

    steps = 60
    monkeypatch.setenv(trace.ENV, str(tmp_path))
    loop = Loop("mmtla", steps, 150 + os.getpid() % 20)
    try:
        loop.start()
        loop.spin_until(steps)
    finally:
        codes = loop.close()
    assert set(codes.values()) == {0}, codes
    tr = trace.load_traces(tmp_path)
    assert set(tr) == {"plant", "ekf", "estimator_bank", "second_level_weights", "controller"}
    assert len(tr["plant"]["out:/trms/encoders"]) == steps
    assert len(tr["controller"]["out:/trms/cmd"]) == steps
    assert len(tr["estimator_bank"]["in:/trms/cmd"]) == steps
    path = trace.critical_path(tr)
    assert len(path["latency"]) == steps
    for h in trace.HOPS:
        assert np.all(path[h] >= 0.0), h
    # lockstep: the plant publishes sample k + 1 only after the command of step k
    assert trace.attribute_misses(path, 0.01)["missed"] == 0
    # the run starts only once every publisher has matched every subscriber
    # (MatchingWatch): the first messages are not held back until a late DDS match
    # (before it, the EKF's first estimate reached the controller 0.5-1.2 s late)
    for hop in ("sample -> EKF", "EKF -> controller", "controller -> plant"):
        assert path[hop][:3].max() < 0.3, (hop, path[hop][:3])


def test_real_time_traces_are_paired_by_step_and_each_lost_command_named():
    """Real time: nodes skip steps and keep-last-1 readers drop superseded messages, so
    the i-th message is not step i; with the step keys and ``dt`` the path pairs the
    messages by step and names the hop where each command that never came was lost."""
    K = 12
    hops = np.tile([0.2, 0.15, 0.3, 0.0, 0.2, 0.3], (K, 1))
    tr = synthetic(hops, np.zeros(K))
    keys = {"plant": {}, "ekf": {}, "controller": {}}
    steps = np.arange(K, dtype=float)
    drop = {("ekf", "in:/trms/encoders"): 3, ("controller", "in:/trms/state_estimate"): 5,
            ("plant", "in:/trms/cmd"): 7}
    for node, series in tr.items():
        for key in list(series):
            if key.startswith("out:/diagnostics"):
                continue
            st = steps.copy()
            gone = [k for (n, s), k in drop.items() if n == node and s == key]
            # downstream of a drop the step is gone too (no estimate, no command)
            down = {"ekf": [3], "controller": [3, 5], "plant": [3, 5]}.get(node, [])
            if key in ("out:/trms/encoders", "in:/trms/theta_s"):
                down = []
            lost = sorted(set(gone) | set(down) | ({7} if key == "in:/trms/cmd" else set()))
            keep = ~np.isin(np.arange(K), lost)
            series[key] = series[key][keep]
            keyed = st[keep] * (DT if key.endswith("encoders") else 1.0)
            keys[node]["step@" + key] = keyed
        series.update(keys[node])
    unpaired = trace.critical_path(tr)  # by position: step 4's times mixed with step 3's
    path = trace.critical_path(tr, DT)
    assert not np.allclose(unpaired["latency"][:4], 1.15e-3)
    np.testing.assert_array_equal(path["step"], np.arange(K))
    done = np.isfinite(path["latency"])
    np.testing.assert_allclose(path["latency"][done], 1.15e-3, atol=1e-12)
    assert np.flatnonzero(~done).tolist() == [3, 5, 7]
    m = trace.attribute_misses(path, DT)
    assert m["never"] == 3 and m["missed"] == 3
    assert m["lost_at"]["sample never reached the EKF"] == 1
    assert m["lost_at"]["estimate never reached the controller"] == 1
    assert m["lost_at"]["command never reached the plant"] == 1
    rows = {r[0]: r[1:] for r in trace.hop_table(path)}
    assert rows["latency"][2] == pytest.approx(1.15)  # the complete steps only


def test_step_keys_are_read_from_serialized_messages():
    from mmtla_control import messages as msgs

    raw = msgs.pack_raw([("step", [17]), ("u", [1.0, -2.0]), ("saturated", [0.0])])
    assert trace.step_key(raw) == 17.0
    enc = msgs.JointStateCodec(["pitch", "yaw"]).encode([0.1, 0.2], 17 * DT)
    assert round(trace.step_key(enc, stamped=True) / DT) == 17
    assert trace.step_key(msgs.pack([("step", [5]), ("x", [1.0, 2.0])])) == 5.0
    assert np.isnan(trace.step_key(b"\x00\x01"))


def test_an_estimate_handed_to_the_controller_in_process_ends_the_ekf_hop():
    """``ekf_controller`` in real time: the controller takes the estimate inside the
    EKF's callback, before the EKF publishes it; the EKF's hop ends at the hand-off,
    the next hop is 0 and the hops still sum to the latency."""
    K = 6
    hops = np.tile([0.2, 0.15, 0.0, 0.0, 0.2, 0.3], (K, 1))
    tr = synthetic(hops, np.zeros(K))
    # the publication after the controller's command: 0.25 ms after the hand-off
    tr["ekf"]["out:/trms/state_estimate"] = tr["controller"]["out:/trms/cmd"] + 0.05e-3
    for dt in (None, DT):
        if dt is not None:  # the same with step keys
            for series in tr.values():
                for key in [k for k in series if not k.startswith(("step@", "out:/diag"))]:
                    series["step@" + key] = np.arange(K) * (DT if "encoders" in key else 1.0)
        path = trace.critical_path(tr, dt)
        np.testing.assert_allclose(path["EKF"], 0.15e-3, atol=1e-12)
        np.testing.assert_allclose(path["EKF -> controller"], 0.0, atol=1e-12)
        np.testing.assert_allclose(sum(path[h] for h in trace.HOPS), path["latency"],
                                   atol=1e-12)
        np.testing.assert_allclose(path["latency"], 0.85e-3, atol=1e-12)
