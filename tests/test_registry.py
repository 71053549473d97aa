"""The plant registry and the one scenario loader: every shipped scenario, every plant."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mmtla_control.registry import PLANTS, plant_spec, register
from mmtla_control.runner import build_parts
from mmtla_control.scenario import ScenarioError, builtin_scenarios, load_scenario

SHIPPED = builtin_scenarios()


def test_every_shipped_scenario_loads_through_the_one_loader():
    assert len(SHIPPED) >= 9
    plants = set()
    for name, path in SHIPPED.items():
        scn = load_scenario(path)
        assert scn.name == name, path
        assert scn.plant in PLANTS
        assert scn.outputs == PLANTS[scn.plant].outputs
        assert set(scn.references) == set(scn.outputs)
        assert scn.lower.size == scn.upper.size == scn.p
        plants.add(scn.plant)
    # every registered plant has a shipped scenario
    assert plants == set(PLANTS)


def test_mmtla_sim_list_exits_0_and_names_every_shipped_scenario():
    proc = subprocess.run([sys.executable, "-m", "mmtla_control.tools.sim_cli", "list"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    listed = [line.split()[0] for line in proc.stdout.splitlines() if line.strip()]
    assert listed == sorted(SHIPPED)
    for name, path in SHIPPED.items():
        assert load_scenario(path).title in proc.stdout, name


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_parts_of_every_scheme_follow_the_registry(name):
    scn = load_scenario(SHIPPED[name])
    spec = scn.spec
    for sch in scn.schemes:
        parts = build_parts(scn, sch)
        assert parts.order == spec.order
        assert parts.model.p == scn.p
        assert parts.scheme.bank.N == parts.scheme.bank.theta0.shape[0]
        # the reference gives the controller as many derivatives as the plant's order
        yd = np.asarray(parts.reference.derivatives(0.0, parts.order))
        assert yd.shape[-1] == spec.order + 1
        if spec.ekf is None:
            assert parts.observer is None and spec.joints == ()
        else:
            assert parts.observer is not None
            assert tuple(parts.measured) == spec.measured_states
            assert len(spec.nominal_theta) == scn.p
            assert tuple(parts.outputs) == spec.output_joints


@pytest.mark.parametrize("plant", ["trms", "heli"])
def test_registry_joints_and_state_indices_match_the_simulator(plant):
    """At thesis fidelity the encoders read the true angles exactly: the registry's
    measured states are the ones the simulator's ``measure()`` returns, in order."""
    spec = plant_spec(plant)
    scn = load_scenario(SHIPPED[f"{plant}_square" if plant == "heli" else "trms_step"])
    sim = spec.make_plant(scn, "thesis")
    u = np.array([1.0, 0.5]) if plant == "trms" else np.array([4.0, 0.2])
    for _ in range(200):
        sim.step(u, 1e-3)
    y = sim.measure()
    assert y.shape == (len(spec.joints),)
    np.testing.assert_array_equal(y, sim.state[list(spec.measured_states)])
    np.testing.assert_array_equal(y[list(spec.output_joints)],
                                  sim.state[list(spec.output_states)])
    # and the angles moved, so the comparison is not between zeros
    assert np.all(np.abs(sim.state[list(spec.output_states)]) > 0)


def test_the_package_imports_no_simulator_package():
    code = ("import sys, mmtla_control.registry, mmtla_control.scenario, "
            "mmtla_control.runner, mmtla_control.tools.sim_cli, mmtla_control.tools.score\n"
            "from mmtla_control.scenario import builtin_scenarios, load_scenario\n"
            "from mmtla_control.runner import build_parts\n"
            "s = load_scenario(builtin_scenarios()['heli_square'])\n"
            "build_parts(s, s.schemes[0])\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('trms_sim', 'heli_sim')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_plant_spec_names_the_registered_plants_and_register_refuses_a_duplicate():
    with pytest.raises(KeyError, match=r"unknown plant 'rocket'.*trms"):
        plant_spec("rocket")
    with pytest.raises(ValueError, match="already registered"):
        register(PLANTS["trms"])


def _variant(tmp_path: Path, base: str, mutate) -> Path:
    raw = yaml.safe_load(Path(SHIPPED[base]).read_text())
    mutate(raw)
    p = tmp_path / f"{base}.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.mark.parametrize("base,mutate,match", [
    # a single-input plant has no EKF: its schema section says so
    ("case_3_1", lambda r: r.update(ekf={"Q": 1.0}), r"top level: unknown key 'ekf'"),
    ("case_3_1", lambda r: r["common"]["controller"].update(gains=[1.0]),
     r"common.controller: unknown key 'gains'"),
    # a rig has no given true parameters and no switching schemes
    ("heli_square", lambda r: r.update(theta={"initial": [0.0]}),
     r"top level: unknown key 'theta'"),
    ("heli_square", lambda r: r["schemes"][0].update(kind="switching"),
     r"schemes\[0\].kind: expected one of \('mmtla', 'single'\)"),
    ("heli_square", lambda r: r["ekf"].update(gain=2.0), r"ekf: unknown key 'gain'"),
    ("heli_square", lambda r: r["plant"].update(faults=[{"t": 1.0, "stuck": "yaw"}]),
     r"plant.faults\[0\].stuck: expected one of the encoders \('elevation', 'pitch', "
     r"'travel'\)"),
    ("heli_square", lambda r: r["common"]["controller"]["gains"].pop("travel"),
     r"common.controller.gains: expected gains per output \('elevation', 'travel'\)"),
    ("trms_step", lambda r: r["plant"].update(model="rocket"), r"unknown plant 'rocket'"),
    ("trms_step", lambda r: r.pop("plant"), r"top level: missing required key 'plant'"),
])
def test_each_plant_checks_its_own_schema_section(tmp_path, base, mutate, match):
    p = _variant(tmp_path, base, mutate)
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(p)
    assert str(p) in str(info.value)
