"""TRMS scenarios: validation, parameter changes, and mmtla-sim on a short horizon."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from mmtla_control.runner import run_scheme
from mmtla_control.scenario import ScenarioError, builtin_scenarios, load_scenario
from mmtla_control.tools.sim_cli import TRMS_TABLES, main
from trms_sim import make_plant
from trms_sim.model import TRMSPlant

SHIPPED = builtin_scenarios()


def test_trms_scenarios_ship_and_validate():
    for name in TRMS_TABLES:
        scn = load_scenario(SHIPPED[name])
        assert scn.outputs == ("pitch", "yaw")
        assert {s.name for s in scn.schemes} == {"mmtla", "single"}
        assert set(scn.thesis) == {"mmtla", "single"}


@pytest.mark.parametrize("mutate,match", [
    (lambda r: r["plant"].update(fidelity="perfect"), "plant.fidelity"),
    (lambda r: r["reference"].pop("yaw"), "one reference per output"),
    (lambda r: r["common"]["controller"]["gains"].update(pitch=[1.0, -1.0, 1.0]),
     "not Hurwitz"),
    (lambda r: r["ekf"].update(theta="magic"), "ekf.theta"),
    (lambda r: r.update(extra=1), "unknown key 'extra'"),
])
def test_trms_schema_errors(tmp_path, mutate, match):
    raw = yaml.safe_load(Path(SHIPPED["trms_step"]).read_text())
    mutate(raw)
    p = tmp_path / "t.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ScenarioError, match=match):
        scn = load_scenario(p)
        scn.horizon = 0.01
        run_scheme(scn, scn.schemes[0], make_plant=make_plant)


def test_parameter_change_applies_at_its_time():
    plant = TRMSPlant(changes=[(0.5, {"km": 0.7})])
    th0 = plant.theta.copy()
    for _ in range(600):
        plant.step([1.0, 0.0], 1e-3)
    assert plant.theta[13] == pytest.approx(0.7 * th0[13])
    np.testing.assert_array_equal(np.delete(plant.theta, 13), np.delete(th0, 13))


def test_mmtla_sim_runs_a_trms_scenario_at_both_fidelities(tmp_path):
    out = tmp_path / "trms.json"
    assert main(["tables", "--plant", "trms", "--horizon", "1.0", "--json", str(out),
                 "--plots", str(tmp_path / "p")]) == 0
    rows = json.loads(out.read_text())
    assert len(rows) == 3 * 2 * 2 * 2  # cases x schemes x fidelities x outputs
    assert {r["fidelity"] for r in rows} == {"thesis", "lab"}
    assert all(r["thesis"] is not None for r in rows if r["fidelity"] == "thesis")
    assert all(r["thesis"] is None for r in rows if r["fidelity"] == "lab")
    for r in rows:
        assert r["extra"]["counters"]["non_finite_u"] == 0
    assert (tmp_path / "p" / "trms_step_thesis_observed.png").exists()
