"""mmtla-experiment end to end: processes, bag, scoring from the bag, exit codes."""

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
HORIZON = 0.5


def _in_process_metrics(scheme, scenario="trms_step"):
    from mmtla_control.core.loop import simulate_mimo
    from mmtla_control.core.metrics import tracking_metrics
    from mmtla_control.runner import build_parts
    from mmtla_control.scenario import load_scenario, resolve_scenario

    scn = load_scenario(resolve_scenario(scenario))
    if scn.plant == "heli":
        from heli_sim import make_plant
    else:
        from trms_sim import make_plant
    parts = build_parts(scn, {s.name: s for s in scn.schemes}[scheme])
    res = simulate_mimo(make_plant(scn, "thesis"), parts.scheme, parts.controller,
                        parts.reference, parts.order, HORIZON, scn.control_period,
                        parts.observer, "nominal", parts.nominal, record_every=1,
                        freeze_when_saturated=scn.freeze_when_saturated, outputs=parts.outputs)
    return {o: tracking_metrics(res.t, res.y[:, i], res.yd[:, i, 0], res.u[:, i],
                                band=scn.band, step=scn.references[o]["type"] == "step")
            for i, o in enumerate(scn.outputs)}


def _check_layouts(b: dict, model, N: int = 4) -> None:
    """Every array topic in the bag has the layout of ``messages.FIELDS`` (the one the
    receivers unpack with), with the sizes of this loop's ``model``."""
    from mmtla_control.messages import layout
    from mmtla_control.nodes.topics import TOPICS

    n, p, m = model.n, model.p, model.m

    want = {"state_estimate": layout("state_estimate", xhat=n),
            "bank_models": layout("bank_models", theta=N * p, prev_errors=N * n),
            "theta_s": layout("theta_s", theta_s=p, w=N),
            "cmd": layout("cmd", u=m),
            "reference": layout("reference", yd=b["reference"]["labels"][1][1]),
            "true_state": layout("true_state", x=n, theta=p),
            "applied": layout("applied", u=m)}
    for key, lay in want.items():
        topic = TOPICS.get(key, "debug/" + key)
        assert [tuple(x) for x in b[topic]["labels"]] == list(lay), (topic, b[topic]["labels"])
    assert b["reference"]["labels"][1][1] % m == 0  # y_d and its derivatives per output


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
    for topic in ("encoders", "debug/true_state", "state_estimate", "bank/models",
                  "theta_s", "cmd", "reference"):
        assert len(b[topic]["t"]) == steps, (topic, len(b[topic]["t"]))
    from mmtla_control.plants.trms import TRMSModel

    _check_layouts(b, TRMSModel())
    # the experiment's own clock (remapped under its namespace): one tick every
    # clock_period (the plant's default, 0.01 s = 10 steps), none lost
    # a stamp is whole nanoseconds: 1e-9 s is its resolution
    np.testing.assert_allclose(b["clock"]["data"][:, 0], np.arange(0, steps, 10) * 1e-3,
                               atol=1e-9)
    # the diagnostics of its five nodes, stamped with sim time (the nodes' clock)
    names = {row[0] for rows in b["diagnostics"]["data"] for row in rows}
    assert names and names <= {f"/trms_mmtla/{n}" for n in (  # (1 Hz: a short run may
        "plant", "ekf", "estimator_bank", "second_level_weights", "controller")}  # miss one)
    loop_stamps = [t for t, rows in zip(b["diagnostics"]["t"], b["diagnostics"]["data"])
                   if not rows[0][0].endswith("/plant")]
    assert loop_stamps and max(loop_stamps) <= HORIZON
    ours = score_bag(bag)
    ref = _in_process_metrics("mmtla")
    for o in ("pitch", "yaw"):
        for k in ("rmse", "ise", "iae", "tv", "ce", "mp"):
            # the same step functions on the same doubles (messages carry them bit for bit); as for
            # the golden files, 1e-9 leaves room only for a reordered floating-point sum
            assert ours[o][k] == pytest.approx(ref[o][k], rel=1e-9, abs=1e-12), (o, k)
    rows = json.loads((out / "metrics.json").read_text())
    assert {r["output"] for r in rows} == {"pitch", "yaw"}
    assert (out / "report.md").exists() and (out / "mmtla" / "tracking.png").exists()
    # rescoring the bag with the CLI gives the same figures
    again = subprocess.run([str(BIN / "mmtla-score"), str(bag)], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 0 and f"rmse={ours['pitch']['rmse']:.4g}" in again.stdout


def test_helicopter_experiment_records_every_topic_and_scores_like_the_in_process_run(
        tmp_path):
    out = tmp_path / "heli"
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "heli", "--scenario", "heli_square",
         "--scheme", "mmtla", "--out", str(out), "--horizon", str(HORIZON), "--no-progress"],
        env=ros_env(34 + 2 * (os.getpid() % 20)), capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    from mmtla_control.tools.score import read_bag, score_bag

    bag = out / "mmtla" / "bag"
    b = read_bag(bag)
    steps = int(round(HORIZON / 1e-3))
    for topic in ("encoders", "debug/true_state", "debug/applied", "state_estimate",
                  "bank/models", "theta_s", "cmd", "reference"):
        assert len(b[topic]["t"]) == steps, (topic, len(b[topic]["t"]))
    assert b["encoders"]["names"] == ["elevation", "pitch", "travel"]
    from mmtla_control.plants.heli import HeliModel

    _check_layouts(b, HeliModel())
    ours = score_bag(bag)  # the outputs told by the joint names: elevation, travel
    assert set(ours) == {"elevation", "travel"}
    ref = _in_process_metrics("mmtla", "heli_square")
    for o in ("elevation", "travel"):
        for k in ("rmse", "ise", "iae", "tv", "ce"):
            # the same step functions on the same doubles (messages carry them bit for bit); as for
            # the golden files, 1e-9 leaves room only for a reordered floating-point sum
            assert ours[o][k] == pytest.approx(ref[o][k], rel=1e-9, abs=1e-12), (o, k)
    again = subprocess.run([str(BIN / "mmtla-score"), str(bag)], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode == 0 and again.stdout.startswith("elevation"), again.stderr
    wrong = subprocess.run([str(BIN / "mmtla-score"), str(bag), "--outputs", "pitch,yaw"],
                           capture_output=True, text=True, timeout=60)
    assert wrong.returncode == 2 and "yaw" in wrong.stderr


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


def test_experiment_params_file_sets_node_parameters_and_refuses_bad_ones(tmp_path):
    """--params: the reference and a gain reach the nodes (seen in the bag); a misspelt
    name, a value a node refuses and a setting of the orchestrator's own: exit 2, named."""
    import yaml

    from mmtla_control.tools.score import read_bag

    def experiment(name, params, domain):
        f = tmp_path / f"{name}.yaml"
        f.write_text(yaml.safe_dump(params))
        return subprocess.run(
            [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", "trms_step",
             "--scheme", "single", "--out", str(tmp_path / name), "--horizon", "0.3",
             "--no-progress", "--params", str(f)],
            env=ros_env(domain), capture_output=True, text=True, timeout=180)

    base = 100 + 4 * (os.getpid() % 10)
    good = experiment("good", {"controller": {"reference": {"pitch": {"value": 0.3}},
                                              "gains_yaw": [30.0, 60.0, 30.0]}}, base)
    assert good.returncode == 0, good.stdout + good.stderr
    b = read_bag(tmp_path / "good" / "single" / "bag")
    yd = b["reference"]["data"][:, 1:].reshape(-1, 2, 4)
    assert np.all(yd[:, 0, 0] == 0.3) and np.all(yd[:, 1, 0] == 1.0)
    rows = json.loads((tmp_path / "good" / "metrics.json").read_text())
    assert all(r["thesis"] is None for r in rows)  # not the thesis's settings any more
    assert "reference.pitch.value = 0.3" in (tmp_path / "good" / "report.md").read_text()

    typo = experiment("typo", {"controller": {"gains_jaw": [30.0, 60.0, 30.0]}}, base + 1)
    assert typo.returncode == 2 and "gains_jaw" in typo.stderr, typo.stderr
    refused = experiment("refused", {"controller": {"reference": {"yaw": {"value": float("nan")}}},
                                     "ekf": {"R": [-1.0, 1.0]}}, base + 2)
    assert refused.returncode == 2, refused.stderr
    assert "reference.yaw.value" in refused.stderr and "parameter R" in refused.stderr
    own = experiment("own", {"plant": {"horizon_steps": 5}}, base + 3)
    assert own.returncode == 2 and "--horizon" in own.stderr, own.stderr
    unknown = experiment("unknown", {"planner": {"x": 1.0}}, base + 3)
    assert unknown.returncode == 2 and "planner" in unknown.stderr


def _lab_run(tmp_path, name: str, seed: int, *options: str) -> Path:
    """A lab-fidelity lockstep run of mmtla (seeded encoder noise, quantization, delay)
    through ``mmtla-experiment``; its output directory."""
    scn = scenario_variant("trms_step", tmp_path, name=f"trms_step_seed{seed}", seed=seed)
    out = tmp_path / name
    proc = subprocess.run(
        [str(BIN / "mmtla-experiment"), "--plant", "trms", "--scenario", str(scn),
         "--scheme", "mmtla", "--fidelity", "lab", "--out", str(out), "--horizon",
         str(HORIZON), "--no-progress", *options],
        env=ros_env(38 + 2 * (os.getpid() % 20) + len(name) % 2), capture_output=True,
        text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out / "mmtla"


#: The loop's topics a lockstep run records, compared bit for bit between runs.
LOOP_TOPICS = ("encoders", "debug/true_state", "debug/applied", "state_estimate",
               "bank/models", "theta_s", "cmd", "reference", "clock")


def _assert_same_messages(a: dict, b: dict) -> None:
    steps = int(round(HORIZON / 1e-3))
    for topic in LOOP_TOPICS:
        assert len(a[topic]["t"]) >= steps // 10, topic
        np.testing.assert_array_equal(a[topic]["t"], b[topic]["t"], err_msg=topic)
        np.testing.assert_array_equal(a[topic]["data"], b[topic]["data"], err_msg=topic)


def test_a_seeded_lockstep_run_records_the_same_bag_every_time(tmp_path):
    """Determinism: two lab-fidelity runs (seeded encoder noise, quantization, delay) with
    the same seed record the same messages on every loop topic, bit for bit and at the
    same stamps; another seed records other encoder readings."""
    from mmtla_control.tools.score import read_bag

    a, b, c = (read_bag(_lab_run(tmp_path, name, seed) / "bag")
               for name, seed in (("a", 3), ("bb", 3), ("c", 4)))
    _assert_same_messages(a, b)
    assert not np.array_equal(a["encoders"]["data"], c["encoders"]["data"])


@pytest.mark.parametrize("how", ["path", "rig"])
def test_nodes_composed_in_one_process_record_the_same_bag(tmp_path, how):
    """``--compose`` (``path``): the EKF and the controller run as two nodes of one process
    (``ekf_controller``, started with both params files; no ekf or controller process of
    their own); ``--compose rig``: the plant with them (``plant_loop``, three params
    files). The seeded lockstep run records the same messages on every loop topic as
    with five processes; the rows say which process held which nodes."""
    from mmtla_control.tools.score import read_bag

    apart = _lab_run(tmp_path, "apart", 3)
    together = _lab_run(tmp_path, "together", 3, "--compose", how)
    _assert_same_messages(read_bag(apart / "bag"), read_bag(together / "bag"))
    name, exe, held = {"path": ("ekf_controller", "mmtla-ekf-controller",
                                ["ekf", "controller"]),
                       "rig": ("plant_loop", "trms-plant-loop",
                               ["plant", "ekf", "controller"])}[how]
    logs = sorted(f.name for f in together.glob("*.log"))
    assert logs == sorted([f"{name}.log", "estimator_bank.log", "second_level_weights.log",
                           *(["plant.log"] if how == "path" else [])]), logs
    started = (together / f"{name}.log").read_text().splitlines()[0]
    assert exe in started and started.count("--params-file") == len(held), started
    rows = json.loads((together / "metrics.json").read_text())
    assert rows[0]["extra"]["processes"][name] == held
    assert "processes" not in json.loads((apart / "metrics.json").read_text())[0]["extra"]
