"""mmtla-experiment --mode realtime: the five-node loop on the wall clock, recorded and
scored, every missed period accounted for.

Timing-tolerant: on a loaded host the loop may miss periods; the test asserts the
recording, the bounds and the accounting, not the latency.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosproc import ros_env, scenario_variant

pytest.importorskip("rclpy")

BIN = Path(sys.executable).parent
PERIOD = 0.005  # 200 Hz, the rate of scripts/bench_realtime.py
HORIZON = 2.0


def test_a_realtime_experiment_records_scores_and_accounts_for_every_missed_period(tmp_path):
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario
    from mmtla_control.tools.score import read_bag

    scn_file = scenario_variant("trms_step", tmp_path, name="trms_step_200hz",
                                horizon=HORIZON, control_period=PERIOD)
    out = tmp_path / "exp"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", str(scn_file),
         "--scheme", "mmtla", "--out", str(out), "--mode", "realtime", "--no-progress"],
        env=ros_env(60 + os.getpid() % 30), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    K = int(round(HORIZON / PERIOD))
    scn = load_scenario(scn_file)
    limit = float(build_parts(scn, scn.schemes[0]).controller.u_limit)

    # the bag: every period's sample and applied voltage, each step once; the commands
    # of the steps the loop computed (the conftest reads the bag with every reader)
    b = read_bag(out / "mmtla" / "bag")
    applied = b["debug/applied"]["data"]
    assert np.array_equal(applied[:, 0], np.arange(K)), "an applied voltage every period"
    assert len(b["encoders"]["t"]) >= K
    cmd_steps = b["cmd"]["data"][:, 0]
    assert np.all(np.diff(cmd_steps) > 0) and 0.5 * K <= len(cmd_steps) <= K + 1, \
        f"{len(cmd_steps)} commands of {K} steps"
    # commands within the controller's limit, and the plant applied no other voltage
    assert np.max(np.abs(b["cmd"]["data"][:, 1:3])) <= limit + 1e-12
    assert np.max(np.abs(applied[:, 1:3])) <= limit + 1e-12

    # scored as in lockstep, with finite figures and no thesis column (timing-dependent)
    rows = json.loads((out / "mmtla" / "metrics.json").read_text())
    assert {r["output"] for r in rows} == {"pitch", "yaw"}
    for r in rows:
        assert r["thesis"] is None and r["extra"]["mode"] == "realtime"
        for key in ("mp", "ess", "tv", "ce", "rmse", "ise", "iae"):
            assert np.isfinite(r["metrics"][key]), (r["output"], key, r["metrics"][key])

    # every missed period is a late command or one that never came; the ones that never
    # came include every sample the EKF and every estimate the controller skipped
    acc = rows[0]["extra"]["realtime"]["accounting"]
    assert acc["periods"] == K
    assert acc["unaccounted"] == 0, acc
    assert acc["missed"] == acc["late"] + acc["never"]
    assert min(acc["ekf_skipped"], acc["controller_skipped"],
               acc["superseded_or_lost"]) >= 0, acc
    assert float(rows[0]["extra"]["realtime"]["summary"]["u_max_abs"]) <= limit + 1e-12
    # the report says the scores depend on timing and prints the counters
    report = (out / "report.md").read_text()
    assert "## Real time" in report and "depend on the timing" in report
    assert "missed periods unaccounted for: 0" in report
    assert "controller: skipped" in report and "ekf: skipped" in report
    # real time runs the plant, the EKF and the controller as three nodes of one process
    # by default
    assert rows[0]["extra"]["processes"] == {
        "plant_loop": ["plant", "ekf", "controller"],
        "estimator_bank": ["estimator_bank"],
        "second_level_weights": ["second_level_weights"]}, rows[0]["extra"]["processes"]
    assert "processes: plant_loop (plant + ekf + controller), estimator_bank" in report
