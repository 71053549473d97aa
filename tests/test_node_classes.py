"""Each node module exposes a module-level rclpy ``Node`` subclass and a plain ``main``.

The nodes are built in this process, as ``main()`` builds them, on a context of their
own (its own ROS domain, a scenario params file): the instance is an rclpy ``Node``,
has declared its parameter table with descriptions (read from the params file, the
structural rows read-only), and is destroyed and its context shut down without error.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

#: module -> (class, node name, parameters its table must declare, the read-only ones)
NODES = {
    "mmtla_control.nodes.ekf_node": (
        "EkfNode", "ekf", {"scenario", "scheme", "max_lag_steps", "Q", "R"},
        {"scenario", "scheme", "max_lag_steps"}),
    "mmtla_control.nodes.bank_node": (
        "EstimatorBankNode", "estimator_bank",
        {"scenario", "scheme", "N", "p", "adaptation_gain", "max_lag_steps", "horizon_steps",
         "box_lower", "box_upper", "models", "observer_A"},
        {"scenario", "scheme", "N", "p", "max_lag_steps", "horizon_steps", "box_lower",
         "box_upper", "models", "observer_A"}),
    "mmtla_control.nodes.weights_node": (
        "SecondLevelWeightsNode", "second_level_weights", {"scenario", "scheme", "N", "gamma"},
        {"scenario", "scheme", "N"}),
    "mmtla_control.nodes.controller_node": (
        "ControllerNode", "controller",
        {"scenario", "scheme", "gains_pitch", "gains_yaw", "estimate_timeout", "sigma_min",
         "u_limit", "reference.pitch.type", "reference.yaw.type"},
        {"scenario", "scheme", "reference.pitch.type", "reference.yaw.type"}),
}

#: The plant node: its class in mmtla_control, its main in each simulator package.
PLANT = ({"scenario", "fidelity", "horizon_steps", "mode", "watchdog_timeout",
          "clock_period", "stats_warmup"},
         {"scenario", "fidelity", "horizon_steps", "mode", "clock_period", "stats_warmup"})

SCENARIO = "trms_square"  # not the nodes' default (trms_step): shows the file was read


@pytest.fixture
def context(tmp_path):
    """An rclpy context of its own: a domain of this test process, the params file."""
    params = tmp_path / "params.yaml"
    params.write_text(f"/**:\n  ros__parameters:\n    scenario: {SCENARIO}\n"
                      "    scheme: mmtla\n")
    ctx = Context()
    rclpy.init(args=["test", "--ros-args", "--params-file", str(params)], context=ctx,
               domain_id=160 + os.getpid() % 40,
               signal_handler_options=SignalHandlerOptions.NO)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _check_node(node, name: str, declared: set[str], read_only: set[str], ctx,
                scenario: str = SCENARIO) -> None:
    assert isinstance(node, Node)
    assert node.get_name() == name
    missing = {p for p in declared if not node.has_parameter(p)}
    assert not missing, f"{name}: parameters not declared: {sorted(missing)}"
    assert node.get_parameter("scenario").value == scenario
    for p in declared:
        d = node.describe_parameter(p)
        assert d.description, f"{name}: parameter {p} has no description"
        assert d.read_only == (p in read_only), f"{name}: {p} read_only is {d.read_only}"
    node.destroy_node()
    assert rclpy.try_shutdown(context=ctx) is None
    assert not ctx.ok()


@pytest.mark.parametrize("module", sorted(NODES))
def test_node_module_exposes_its_node_class_and_main(module, context):
    mod = importlib.import_module(module)
    cls_name, name, declared, read_only = NODES[module]
    cls = getattr(mod, cls_name)
    assert inspect.isclass(cls) and issubclass(cls, Node) and cls.__module__ == module
    assert cls_name in mod.__all__ and "main" in mod.__all__
    assert list(inspect.signature(mod.main).parameters) == ["args"]
    assert inspect.signature(mod.main).parameters["args"].default is None
    _check_node(cls(context=context), name, declared, read_only, context)


@pytest.mark.parametrize("sim", ["trms_sim", "heli_sim"])
def test_plant_node_class_with_each_simulator(sim, context):
    from mmtla_control.nodes.plant_node import PlantNode

    sim_node = importlib.import_module(f"{sim}.plant_node")
    assert list(inspect.signature(sim_node.main).parameters) == ["args"]
    make_plant = importlib.import_module(sim).make_plant
    # a scenario of the simulator's plant (the helicopter's overrides the params file)
    scenario = {"trms_sim": SCENARIO, "heli_sim": "heli_square"}[sim]
    node = PlantNode(make_plant, context=context,
                     parameter_overrides=[Parameter("scenario", value=scenario)])
    assert node.scn.plant == sim.removesuffix("_sim")
    _check_node(node, "plant", *PLANT, context, scenario=scenario)


def test_a_node_with_a_bad_parameter_is_not_built(context):
    """Built in-process, an invalid params value raises the ValueError naming it (the
    node's ``main`` turns it into exit code 2)."""
    from mmtla_control.nodes.weights_node import SecondLevelWeightsNode

    with pytest.raises(ValueError, match="parameter scheme: 'nope'"):
        SecondLevelWeightsNode(context=context, parameter_overrides=[
            Parameter("scheme", value="nope")])


def test_each_nodes_module_declares_what_it_defines():
    """``__all__`` of every module of ``mmtla_control.nodes``: each name exists, and every
    public class, function and constant defined there (not imported) is listed."""
    import pkgutil

    import mmtla_control.nodes as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        mod = importlib.import_module(f"{pkg.__name__}.{info.name}")
        assert mod.__doc__, f"{info.name}: no module docstring"
        names = set(mod.__all__)
        assert not names - set(vars(mod)), f"{info.name}: __all__ names what is not there"
        tree = ast.parse(Path(mod.__file__).read_text())
        defined = set()
        for st in tree.body:
            if isinstance(st, ast.FunctionDef | ast.ClassDef):
                defined.add(st.name)
            elif isinstance(st, ast.Assign | ast.AnnAssign):
                targets = st.targets if isinstance(st, ast.Assign) else [st.target]
                defined |= {x.id for x in targets if isinstance(x, ast.Name)}
        defined = {n for n in defined if not n.startswith("_")}
        assert defined <= names, f"{info.name}: not in __all__: {sorted(defined - names)}"


def test_realtime_plant_keeps_to_the_wall_clock_grid_after_a_late_tick(context, monkeypatch):
    """The real-time plant's tick rule, its clock driven by hand: a tick late by most of a
    period closes the periods due by then (the next step's included, as a tick up to a
    tenth of a period early is that step's); the next tick on the timer's grid then has
    nothing due and advances nothing, so the rig stays on the wall-clock grid instead of
    a period ahead of it (which also put its watchdog's bound a period off)."""
    import types

    import trms_sim
    from mmtla_control.nodes import plant_node
    from mmtla_control.nodes.plant_node import PlantNode

    now = [1000.0]
    monkeypatch.setattr(plant_node, "time", types.SimpleNamespace(monotonic=lambda: now[0]))
    node = PlantNode(trms_sim.make_plant, context=context, parameter_overrides=[
        Parameter("scenario", value=SCENARIO), Parameter("mode", value="realtime")])
    try:
        node.on_start(None, types.SimpleNamespace(success=None, message=""))
        node.timer.cancel()  # the ticks come from this test
        dt, t0 = node.dt, node.t0
        steps = []
        for n in (1.0, 2.0, 3.95, 4.0, 5.0, 6.0):  # the 4th period's tick 0.95 late
            now[0] = t0 + n * dt
            node.on_tick()
            steps.append(node.k)
        assert steps == [1, 2, 4, 4, 5, 6], steps
    finally:
        node.destroy_node()
