"""Jump-aware MMTLA over the nodes: lockstep equal to the in-process run, its counters on
/diagnostics and in the rows, and its settings refused with the key named."""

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

#: A short trms_faults variant in which both of the scheme's actions happen: the tail
#: rotor loses 70 % of its gain at 0.5 s, and with a sensitive detector (drift 2, a
#: noise floor of 1e-4, a 50 ms noise time constant) and a 0.1 s prune dwell the run of
#: 800 steps prunes and re-adds models and re-seeds the bank once (in process: a
#: detection at 0.784 s, 7 models pruned). The shipped row's settings do not fire on
#: the TRMS (docs/jump_aware.md); this checks the machinery, not the tuning.
SENSITIVE = {"drift": 2.0, "threshold": 0.01, "holdoff": 0.3, "noise_tau": 0.05,
             "noise_floor": 1.0e-4, "prune_dwell": 0.1, "prune_weight": 0.05}
STEPS = 800


def _variant(tmp_path: Path) -> Path:
    import yaml

    from mmtla_control.scenario import resolve_scenario

    d = yaml.safe_load(Path(resolve_scenario("trms_faults")).read_text())
    d["name"] = "trms_jump_short"
    d["plant"]["changes"] = [{"t": 0.5, "scale": {"kt": 0.3}}]
    d["plant"]["faults"] = []
    d["horizon"] = STEPS * d["control_period"]
    sch = next(s for s in d["schemes"] if s["name"] == "mmtla_jump")
    sch["jump_aware"] = {**sch["jump_aware"], **SENSITIVE}
    d["schemes"] = [sch]
    f = tmp_path / "trms_jump_short.yaml"
    f.write_text(yaml.safe_dump(d, sort_keys=False))
    return f


def _in_process(path: Path):
    from mmtla_control.core.loop import simulate_mimo
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario
    from trms_sim import make_plant

    scn = load_scenario(path)
    parts = build_parts(scn, scn.schemes[0])
    return simulate_mimo(make_plant(scn, "thesis"), parts.scheme, parts.controller,
                         parts.reference, parts.order, scn.horizon, scn.control_period,
                         parts.observer, "nominal", parts.nominal, record_every=1,
                         freeze_when_saturated=scn.freeze_when_saturated,
                         outputs=parts.outputs)


def test_jump_aware_experiment_is_lockstep_equal_to_the_in_process_run(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from mmtla_control.tools.score import read_bag

    scn_file = _variant(tmp_path)
    ref = _in_process(scn_file)
    c = ref.counters
    # the run exercises both actions (else the equality below would prove little)
    assert c["detections"] >= 1 and c["reseedings"] == c["detections"] and c["pruned"] >= 1
    out = tmp_path / "exp"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", str(scn_file),
         "--scheme", "mmtla_jump", "--out", str(out), "--no-progress"],
        env=ros_env(60 + os.getpid() % 20), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bag = out / "mmtla_jump" / "bag"
    b = read_bag(bag)
    cmd, ths = b["cmd"]["data"], b["theta_s"]["data"]
    assert [int(s) for s in cmd[:, 0]] == list(range(STEPS))
    m, p = ref.u.shape[1], ref.theta_c.shape[1]
    # the same doubles through the same functions in the same order: as for the golden
    # files, 1e-9 leaves room only for a reordered floating-point sum
    np.testing.assert_allclose(cmd[:, 1:1 + m], ref.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ths[:, 1:1 + p], ref.theta_c, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ths[:, 1 + p:], ref.w, rtol=0, atol=1e-9)
    rows = json.loads((out / "mmtla_jump" / "metrics.json").read_text())
    want = {k: c[k] for k in ("detections", "reseedings", "pruned", "added",
                              "detection_times")}
    assert all(r["extra"]["counters"] == want for r in rows), (rows[0]["extra"], want)
    # /diagnostics as a subscriber (the experiment's recorder) saw them: the second
    # level's counters and last detection time, the bank's restarts
    seen: dict[str, dict[str, str]] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as rd:
        for conn, _, raw in rd.messages([x for x in rd.connections
                                         if x.topic == "/diagnostics"]):
            for st in rd.deserialize(raw, conn.msgtype).status:
                seen.setdefault(st.name.rsplit("/", 1)[-1], {}).update(
                    {v.key: v.value for v in st.values})
    w = seen["second_level_weights"]
    assert int(w["detections"]) == c["detections"] and int(w["pruned"]) == c["pruned"]
    assert float(w["last_detection_time"]) == c["detection_times"][-1]
    assert int(seen["estimator_bank"]["reseeds_applied"]) >= c["detections"]


@pytest.mark.parametrize("key,value", [("jump_aware.drift", 0.5),
                                       ("jump_aware.prune_weight", 0.3)])
def test_a_bad_jump_aware_parameter_stops_the_weights_node_naming_it(tmp_path, key, value):
    """drift must exceed 1 (z has mean 1 on noise); prune_weight * N must stay below 1
    (4 models: 0.3 * 4 = 1.2)."""
    import yaml

    f = tmp_path / "params.yaml"
    f.write_text(yaml.safe_dump({"/t/second_level_weights": {"ros__parameters": {
        "scenario": "trms_faults", "scheme": "mmtla_jump", key: value}}}))
    p = subprocess.run([str(BIN / "mmtla-weights"), "--ros-args", "-r", "__ns:=/t",
                        "--params-file", str(f)], env=ros_env(80 + os.getpid() % 20),
                       capture_output=True, text=True, timeout=120)
    line = p.stderr.strip().splitlines()[-1]
    assert p.returncode == 2, p.stderr
    assert "not started" in line and key in line, line
