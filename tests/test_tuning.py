"""Live tuning that leaves a trace: mmtla-tune list/get/set/dump, the bag's parameter
changes at the step they took effect, the report, segment scoring and the dump's round
trip into a new run."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosproc import NodeProcesses, ros_env

from mmtla_control.tools.experiment import load_overrides, parse_live_change
from mmtla_control.tools.score import live_changes
from mmtla_control.tools.tune import _legacy, closest_names, dump_document, unknown_parameter

BIN = Path(sys.executable).parent


def test_dump_document_is_a_params_file_that_load_overrides_reads_back(tmp_path):
    values = {"/trms_mmtla/controller": {"gains_yaw": [30.0, 60.0, 30.0],
                                         "reference.pitch.value": 0.3, "u_limit": 2.5},
              "/trms_mmtla/second_level_weights": {"gamma": 500.0}}
    f = tmp_path / "tuned.yaml"
    f.write_text(dump_document(values))
    doc = yaml.safe_load(f.read_text())
    assert doc["/trms_mmtla/controller"]["ros__parameters"]["reference"] == {
        "pitch": {"value": 0.3}}
    assert load_overrides(f) == {
        "controller": {"gains_yaw": [30.0, 60.0, 30.0], "reference.pitch.value": 0.3,
                       "u_limit": 2.5},
        "second_level_weights": {"gamma": 500.0}}


def test_unknown_names_are_named_with_the_closest_ones():
    names = ["gains_pitch", "gains_yaw", "estimate_timeout", "u_limit", "sigma_min"]
    assert closest_names("gain_yaw", names)[0] == "gains_yaw"
    err = str(unknown_parameter("/trms/controller", "gain_yaw", names))
    assert "/trms/controller" in err and "'gain_yaw'" in err and "gains_yaw" in err


def test_the_older_command_forms_still_work():
    assert _legacy(["/n", "x", "1.0"]) == ["set", "/n", "x", "1.0"]
    assert _legacy(["/n", "x", "--get"]) == ["get", "/n", "x"]
    assert _legacy(["/n", "x"]) == ["get", "/n", "x"]
    assert _legacy(["/n", "--list"]) == ["list", "/n"]
    assert _legacy(["/n", "x", "-3.0", "--timeout", "5"]) == ["--timeout", "5", "set", "/n",
                                                             "x", "-3.0"]
    assert _legacy(["dump", "/n", "/m"]) == ["dump", "/n", "/m"]


def test_scripted_changes_are_checked_before_the_run():
    c = parse_live_change("1500", "controller", "gains_yaw", "[30, 60, 30]")
    assert (c.step, c.node, c.name, c.value) == (1500, "controller", "gains_yaw", [30, 60, 30])
    for args, word in ((("x", "controller", "a", "1"), "integer"),
                       (("0", "controller", "a", "1"), ">= 1"),
                       (("10", "planner", "a", "1"), "planner"),
                       (("10", "controller", "a", "[1,"), "YAML")):
        with pytest.raises(ValueError, match=word):
            parse_live_change(*args)


def test_live_changes_give_old_and_new_values_at_their_step():
    dt = 1e-3
    b = {"parameter_changes": {"t": np.array([0.0, 0.0, 1.5, 2.0]), "data": [
        {"node": "/a/controller", "new": {"g": [1.0], "u": 2.5}, "changed": {}},
        {"node": "/a/ekf", "new": {"Q": [1.0]}, "changed": {}},
        {"node": "/a/controller", "new": {}, "changed": {"g": [2.0]}},
        {"node": "/a/controller", "new": {}, "changed": {"g": [3.0], "u": 1.0}}]}}
    initial, changes = live_changes(b, dt)
    assert initial == {"/a/controller": {"g": [1.0], "u": 2.5}, "/a/ekf": {"Q": [1.0]}}
    assert changes == [
        {"node": "/a/controller", "parameter": "g", "old": [1.0], "new": [2.0], "t": 1.5,
         "step": 1500},
        {"node": "/a/controller", "parameter": "g", "old": [2.0], "new": [3.0], "t": 2.0,
         "step": 2000},
        {"node": "/a/controller", "parameter": "u", "old": 2.5, "new": 1.0, "t": 2.0,
         "step": 2000}]
    assert live_changes({}, dt) == ({}, [])


def _tune(env, *args):
    return subprocess.run([str(BIN / "mmtla-tune"), *args], env=env, capture_output=True,
                          text=True, timeout=60)


def test_tune_lists_gets_refuses_unknown_names_and_dumps_a_file_a_node_starts_from(tmp_path):
    """mmtla-tune against a running controller node: list (types, ranges, tunable or
    read-only), get, an unknown name (named, with the closest), set, dump; a new node
    started with --params-file on the dump has the dumped values."""
    domain = 150 + os.getpid() % 20
    env = ros_env(domain)
    ns = "/tuned"
    procs = NodeProcesses(domain, ns, {"scenario": "trms_step", "scheme": "mmtla"})
    procs.start("controller", "mmtla-controller")
    try:
        listed = _tune(env, "list", f"{ns}/controller")
        assert listed.returncode == 0, listed.stderr
        lines = {ln.split()[0]: ln for ln in listed.stdout.splitlines()}
        assert "double array" in lines["gains_yaw"] and "tunable" in lines["gains_yaw"]
        assert "read-only" in lines["scenario"]
        assert "in [" in lines["estimate_timeout"]  # its range
        unknown = _tune(env, "set", f"{ns}/controller", "gain_yaw", "[1.0, 2.0, 3.0]")
        assert unknown.returncode == 2
        assert f"{ns}/controller" in unknown.stderr and "'gain_yaw'" in unknown.stderr
        assert "gains_yaw" in unknown.stderr, unknown.stderr
        unknown_get = _tune(env, "get", f"{ns}/controller", "u_limt")
        assert unknown_get.returncode == 2 and "u_limit" in unknown_get.stderr
        assert _tune(env, "set", f"{ns}/controller", "gains_yaw", "[30, 60, 30]").returncode == 0
        assert _tune(env, "set", f"{ns}/controller", "u_limit", "2").returncode == 0  # float
        got = _tune(env, "get", f"{ns}/controller", "gains_yaw")
        assert got.returncode == 0 and "[30.0, 60.0, 30.0]" in got.stdout
        dump = tmp_path / "tuned.yaml"
        dumped = _tune(env, "dump", f"{ns}/controller", "--output", str(dump))
        assert dumped.returncode == 0, dumped.stderr
    finally:
        codes = procs.stop()
    assert codes == {"controller": 0}
    params = yaml.safe_load(dump.read_text())[f"{ns}/controller"]["ros__parameters"]
    assert params["gains_yaw"] == [30.0, 60.0, 30.0] and params["u_limit"] == 2.0
    assert "scenario" not in params and "use_sim_time" not in params  # tunables only
    again = NodeProcesses(domain, ns, {"scenario": "trms_step", "scheme": "mmtla"})
    again.procs["controller"] = subprocess.Popen(
        [str(BIN / "mmtla-controller"), "--ros-args", "-r", f"__ns:={ns}", "-p",
         "scenario:=trms_step", "--params-file", str(dump)], env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        got = _tune(env, "get", f"{ns}/controller", "gains_yaw")
        lim = _tune(env, "get", f"{ns}/controller", "u_limit")
    finally:
        codes = again.stop()
    assert codes == {"controller": 0}
    assert "[30.0, 60.0, 30.0]" in got.stdout and lim.stdout.strip() == "2.0"


def _experiment(tmp_path, name, domain, *extra):
    out = tmp_path / name
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "mmtla", "--out", str(out), "--horizon", str(HORIZON), "--no-progress",
         *extra], env=ros_env(domain), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


HORIZON = 2.0
STEPS = int(round(HORIZON / 1e-3))
AT = 800
NEW_GAINS = [30.0, 60.0, 30.0]


def _in_process_u(tmp_path, gains_yaw=None):
    """Commands of the in-process run of trms_step (mmtla), optionally other yaw gains."""
    from mmtla_control.scenario import resolve_scenario

    d = yaml.safe_load(resolve_scenario("trms_step").read_text())
    if gains_yaw is not None:
        d["common"]["controller"]["gains"]["yaw"] = gains_yaw
    d["name"] = "trms_step_tuned" if gains_yaw else "trms_step"
    d["horizon"] = HORIZON
    f = tmp_path / f"{d['name']}.yaml"
    f.write_text(yaml.safe_dump(d, sort_keys=False))
    return _simulate_u(f)


def _simulate_u(path):
    from mmtla_control.runner import run_scheme
    from mmtla_control.scenario import load_scenario

    scn = load_scenario(path)
    spec = next(s for s in scn.schemes if s.name == "mmtla")
    return run_scheme(scn, spec, fidelity="thesis").result.u


def test_a_live_change_is_in_the_bag_at_its_step_in_the_report_and_the_segments(tmp_path):
    from mmtla_control.tools.score import read_bag

    base = 160 + 2 * (os.getpid() % 20)
    out = _experiment(tmp_path, "live", base, "--set", str(AT), "controller", "gains_yaw",
                      json.dumps(NEW_GAINS))
    bag = out / "mmtla" / "bag"
    b = read_bag(bag)
    initial, changes = live_changes(b, 1e-3)
    ns = "/trms_mmtla"
    assert set(initial) == {f"{ns}/{n}" for n in ("ekf", "estimator_bank",
                                                   "second_level_weights", "controller")}
    assert "gains_yaw" in initial[f"{ns}/controller"]
    assert "scenario" not in initial[f"{ns}/controller"]  # read-only: not a tuning
    assert len(changes) == 1, changes
    c = changes[0]
    assert (c["node"], c["parameter"], c["new"]) == (f"{ns}/controller", "gains_yaw",
                                                     NEW_GAINS)
    assert c["old"] == initial[f"{ns}/controller"]["gains_yaw"]
    k = c["step"]
    assert AT <= k < STEPS and c["t"] == pytest.approx(k * 1e-3, abs=1e-12)
    # took effect at step k exactly: the commands before it are those of the unchanged
    # run, the one of step k is not (the yaw error is far from zero at 0.8-2 s)
    u = b["cmd"]["data"][:, 1:3]
    ref = _in_process_u(tmp_path)
    np.testing.assert_allclose(u[:k], ref[:k], rtol=0, atol=1e-9)
    assert np.abs(u[k] - ref[k]).max() > 1e-6, (k, u[k], ref[k])
    # /parameter_events as rclpy publishes it, for the tools that read that topic
    assert any(ev["changed"].get("gains_yaw") == NEW_GAINS
               for ev in b["parameter_events"]["data"])
    # the report and metrics list it
    report = (out / "report.md").read_text()
    assert "Live changes" in report and f"| {k} |" in report and "gains_yaw" in report
    rows = json.loads((out / "metrics.json").read_text())
    assert all(r["extra"]["live_changes"] == changes for r in rows)
    assert all(r["thesis"] is None for r in rows)
    # segments: [0, k) and [k, STEPS), each scored on its own stretch
    seg_json = tmp_path / "segments.json"
    seg = subprocess.run([str(BIN / "mmtla-score"), str(bag), "--segments", "--json",
                          str(seg_json)], capture_output=True, text=True, timeout=60)
    assert seg.returncode == 0, seg.stderr
    assert "by segment" in seg.stdout and "gains_yaw" in seg.stdout
    segs = json.loads(seg_json.read_text())
    assert [(s["from_step"], s["to_step"]) for s in segs] == [(0, k), (k, STEPS)]
    y, yd = b["encoders"]["data"][:, 1], b["reference"]["data"][:, 1 + 4]  # yaw, y_d of yaw
    for s in segs:
        a, z = s["from_step"], s["to_step"]
        rmse = float(np.sqrt(np.mean((y[a:z] - yd[a:z]) ** 2)))
        assert s["metrics"]["yaw"]["rmse"] == pytest.approx(rmse, rel=1e-12)
    # the settings at the end, as a params file: a new run started from it runs with the
    # changed gains from its first step: its commands are the in-process run's with them
    tuned = out / "mmtla" / "params" / "tuned.yaml"
    doc = yaml.safe_load(tuned.read_text())
    assert doc[f"{ns}/controller"]["ros__parameters"]["gains_yaw"] == NEW_GAINS
    again = _experiment(tmp_path, "again", base + 1, "--params", str(tuned))
    b2 = read_bag(again / "mmtla" / "bag")
    initial2, changes2 = live_changes(b2, 1e-3)
    assert changes2 == [] and initial2[f"{ns}/controller"]["gains_yaw"] == NEW_GAINS
    np.testing.assert_allclose(b2["cmd"]["data"][:, 1:3], _in_process_u(tmp_path, NEW_GAINS),
                               rtol=0, atol=1e-9)


def test_a_refused_scripted_change_fails_the_run_with_the_reason(tmp_path):
    out = tmp_path / "refused"
    start = time.monotonic()
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "single", "--out", str(out), "--horizon", "1.0", "--no-progress",
         "--set", "100", "controller", "gains_yaw", "[1.0, -2.0, 3.0]"],
        env=ros_env(200 + os.getpid() % 20), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "gains_yaw" in proc.stderr and "Hurwitz" in proc.stderr, proc.stderr
    assert (out / "single" / "bag" / "metadata.yaml").exists()  # closed cleanly
    assert time.monotonic() - start < 300
    typo = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
         "--scheme", "single", "--out", str(tmp_path / "typo"), "--horizon", "1.0",
         "--no-progress", "--set", "100", "controller", "gain_yaw", "[30, 60, 30]"],
        env=ros_env(200 + os.getpid() % 20), capture_output=True, text=True, timeout=300)
    assert typo.returncode == 2 and "gain_yaw" in typo.stderr, typo.stderr
