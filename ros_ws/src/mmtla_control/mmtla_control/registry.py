"""The plant registry: every fact about a plant in one entry, :data:`PLANTS`.

One :class:`PlantSpec` per plant, keyed by the name a scenario gives in
``plant.model`` (like the storage plugins rosbags registers in ``STORAGE_PLUGINS``):
its outputs, its encoder joints (in the order of the simulator's ``measure()``),
the state indices they measure, the nominal parameter vector, the order of the
reference it needs, the factories of its controller-side model, controller and
extended Kalman filter, the simulator it runs against (named, imported only when
a run asks for it: on a real rig there is none), and its section of the scenario
schema (the keys its ``plant``, ``common``, ``common.controller``,
``common.observer`` and ``ekf`` sections accept). The scenario loader
(:mod:`.scenario`), the runner (:mod:`.runner`), the nodes and the tools read
plant facts from here only.

Two loops exist in the core: :func:`core.loop.simulate` for the single-input
plants of chapters 3-4 (the true parameters are given and the state is measured)
and :func:`core.loop.simulate_mimo` for the laboratory rigs of chapters 5-6
(encoders, an EKF, constants changed by a factor); :attr:`PlantSpec.loop` says
which one a plant uses.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .plants import heli, siso, trms

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["PLANTS", "PlantSpec", "Schema", "plant_spec", "register"]

#: ``(required keys, optional keys)`` of one section of a scenario file
Keys = tuple[frozenset[str], frozenset[str]]


def _k(required: set[str], optional: set[str]) -> Keys:
    return frozenset(required), frozenset(optional)


@dataclass(frozen=True)
class Schema:
    """The sections of a scenario file whose keys depend on the plant.

    ``top`` holds the plant's top-level keys beyond the ones every scenario has;
    ``ekf`` is ``None`` for a plant without an observer of its own; ``controller_defaults``
    fills the keys of ``common.controller`` a file leaves out; ``scheme_kinds`` and
    ``scheme_optional`` say which schemes the plant's loop can run.
    """

    top: Keys
    plant: Keys
    common: Keys
    controller: Keys
    observer: Keys
    ekf: Keys | None
    scheme_kinds: tuple[str, ...]
    scheme_optional: frozenset[str]
    controller_defaults: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PlantSpec:
    """Everything the suite knows about one plant.

    Attributes
    ----------
    name : str
        The ``plant.model`` of its scenarios.
    loop : {"siso", "mimo"}
        Which core loop runs it (see the module docstring).
    outputs : tuple of str
        Names of the controlled outputs, in the order of ``u``, ``y`` and the references.
    joints : tuple of str
        Encoder (measured joint) names, in the order of the simulator's ``measure()``
        (empty for the single-input plants, whose state is measured).
    measured_states : tuple of int
        State index of each joint (the EKF's measurement, eq. 5.16).
    output_states : tuple of int
        State index of each output (for scoring the true output).
    order : int
        Derivatives of the reference the controller needs (relative degree; 4 for the
        helicopter's dynamic extension, eq. 6.12).
    model : callable
        ``model(options) -> model``: the controller-side model; ``options`` is the
        scenario's ``plant.options`` (the rigs' options configure their simulator, not
        the model).
    controller : callable
        ``controller(scenario, model) -> controller`` from ``common.controller``.
    ekf : callable or None
        ``ekf(scenario, model) -> observer`` from the ``ekf`` section (``None``: the
        plant's loop has no observer of its own).
    simulator : str
        ``"module:function"`` of ``make_plant(scenario, fidelity)``, imported by
        :meth:`make_plant` only.
    schema : Schema
        Its sections of the scenario schema.
    nominal_theta : ndarray or None
        The nominal parameters (Tables 5.1, 6.1), the EKF's ``theta: nominal``.
    fidelities : tuple of str
        Fidelity levels of its simulator (empty: one).
    input_labels : tuple of str
        Axis labels of the inputs in the plots.
    disturbance_states : tuple of int
        States an offset-free scheme's EKF disturbances enter (one per measured
        output, on the state that carries its second derivative; ``core.offset_free``).
    """

    name: str
    loop: Literal["siso", "mimo"]
    outputs: tuple[str, ...]
    joints: tuple[str, ...]
    measured_states: tuple[int, ...]
    output_states: tuple[int, ...]
    order: int
    model: Callable[[Mapping[str, Any]], Any]
    controller: Callable[[Scenario, Any], Any]
    ekf: Callable[[Scenario, Any], Any] | None
    simulator: str
    schema: Schema
    nominal_theta: np.ndarray | None = None
    fidelities: tuple[str, ...] = ()
    input_labels: tuple[str, ...] = ("u",)
    disturbance_states: tuple[int, ...] = ()

    @property
    def output_joints(self) -> tuple[int, ...]:
        """Index in :attr:`joints` (and in ``measure()``) of each output."""
        return tuple(self.joints.index(o) for o in self.outputs)

    def make_plant(self, scn: Scenario, fidelity: str | None = None) -> Any:
        """The simulated plant of a scenario, from the simulator named by :attr:`simulator`.

        Raises
        ------
        ImportError
            The simulator package is not installed (a real rig has none).
        """
        module, _, attr = self.simulator.partition(":")
        factory = getattr(importlib.import_module(module), attr)
        return factory(scn, fidelity if fidelity is not None else scn.fidelity)


#: name -> plant; :func:`register` adds one
PLANTS: dict[str, PlantSpec] = {}


def register(spec: PlantSpec) -> PlantSpec:
    """Add a plant to :data:`PLANTS` (its name must be new)."""
    if spec.name in PLANTS:
        raise ValueError(f"plant {spec.name!r} is already registered")
    if spec.joints and spec.output_states != tuple(spec.measured_states[j]
                                                   for j in spec.output_joints):
        raise ValueError(f"plant {spec.name!r}: output_states {spec.output_states} are not "
                         f"the measured states of its output joints")
    PLANTS[spec.name] = spec
    return spec


def plant_spec(name: str) -> PlantSpec:
    """The registered plant ``name``; ``KeyError`` naming the registered ones otherwise."""
    try:
        return PLANTS[name]
    except KeyError:
        raise KeyError(f"unknown plant {name!r}; registered: {sorted(PLANTS)}") from None


# --- single-input plants (chapters 3-4) --------------------------------------------------

def _siso_controller(scn: Scenario, model: Any) -> Any:
    """Feedback linearizing control (3.13) or (4.14), gains ``c`` of ``common.controller``."""
    from .core.linearizing import LinearizingController, NonlinearLinearizingController

    c = scn.controller
    if model.kind == "linear":
        return LinearizingController(model, c["c"], c.get("u_limit"),
                                     float(c.get("den_min", 1e-6)))
    return NonlinearLinearizingController(model, c["c"], c.get("u_limit"),
                                          float(scn.common.get("d_min", 0.05)),
                                          float(c.get("g_min", 1e-3)))


_SISO_SCHEMA = Schema(
    top=_k({"theta"}, {"substeps", "noise_std", "control_mode"}),
    plant=_k({"model"}, {"x0", "options"}),
    common=_k({"controller", "adaptation_gain"}, {"observer", "d_min"}),
    controller=_k({"c"}, {"u_limit", "den_min", "g_min"}),
    observer=_k(set(), {"A", "lambdas", "Q"}),
    ekf=None,
    scheme_kinds=("mmtla", "single", "switching"),
    scheme_optional=frozenset({"label", "weights", "switching", "project_models",
                               "recovery_window"}),
)


def _siso_model(cls: type) -> Callable[[Mapping[str, Any]], Any]:
    def make(options: Mapping[str, Any]) -> Any:
        return cls(**options)
    return make


for _cls in siso.MODELS.values():
    register(PlantSpec(
        name=_cls.name, loop="siso", outputs=("y",), joints=(), measured_states=(),
        output_states=(), order=int(_cls.gamma if _cls.kind == "linear" else _cls.n),
        model=_siso_model(_cls), controller=_siso_controller, ekf=None,
        simulator="mmtla_control.simulators.siso:make_plant", schema=_SISO_SCHEMA))


# --- laboratory rigs (chapters 5-6) ------------------------------------------------------

def _rig_ekf(scn: Scenario, model: Any) -> Any:
    """Continuous-discrete EKF (5.16-5.19) on the plant's measured states; ``None`` when
    the scenario's ``ekf.enabled`` is false (the loop then uses the true state)."""
    from .core.ekf import ContinuousDiscreteEKF

    ek = scn.ekf
    if not ek.get("enabled", True):
        return None
    return ContinuousDiscreteEKF(model, PLANTS[scn.plant].measured_states,
                                 ek.get("Q", 1.0 / 3.0), ek.get("R", 0.1 / 3.0),
                                 ek.get("P0", 1.0), ek.get("noise_time", "continuous"))


def _trms_controller(scn: Scenario, model: Any) -> Any:
    """Static MIMO feedback linearization (5.10) with the gains per output."""
    from .core.linearizing import MIMOLinearizingController

    return MIMOLinearizingController(model, scn.gains, scn.u_limit, scn.sigma_min)


def _heli_controller(scn: Scenario, model: Any) -> Any:
    """Dynamic extension of the thrust (6.12) and static linearization of the extension."""
    from .core.linearizing import DynamicExtensionController

    return DynamicExtensionController(model, scn.gains, scn.control_period, scn.v_max,
                                      scn.z1_min, scn.sigma_min)


def _rig_schema() -> Schema:
    return Schema(
        top=_k(set(), {"ekf"}),
        plant=_k({"model"}, {"fidelity", "options", "changes", "x0", "faults"}),
        common=_k({"controller", "adaptation_gain", "observer"}, set()),
        controller=_k({"gains"}, {"u_limit", "sigma_min", "freeze_when_saturated", "v_max",
                                  "z1_min"}),
        observer=_k({"A"}, set()),
        ekf=_k(set(), {"Q", "R", "P0", "theta", "noise_time", "enabled"}),
        scheme_kinds=("mmtla", "single"),
        scheme_optional=frozenset({"label", "weights", "project_models", "offset_free"}),
        controller_defaults=MappingProxyType({
            "u_limit": 2.5, "sigma_min": 1e-3, "freeze_when_saturated": True,
            "v_max": 24.0, "z1_min": 0.2}),
    )


register(PlantSpec(
    name="trms", loop="mimo", outputs=("pitch", "yaw"), joints=("pitch", "yaw"),
    measured_states=(0, 2), output_states=(0, 2), order=3,
    model=lambda options: trms.TRMSModel(), controller=_trms_controller, ekf=_rig_ekf,
    simulator="trms_sim:make_plant", schema=_rig_schema(),
    nominal_theta=trms.NOMINAL_THETA, fidelities=("thesis", "lab"),
    input_labels=("u_v (main) [V]", "u_h (tail) [V]"), disturbance_states=(1, 3)))

register(PlantSpec(
    name="heli", loop="mimo", outputs=("elevation", "travel"),
    joints=("elevation", "pitch", "travel"), measured_states=(0, 2, 4), output_states=(0, 4),
    order=4, model=lambda options: heli.HeliModel(), controller=_heli_controller,
    ekf=_rig_ekf, simulator="heli_sim:make_plant", schema=_rig_schema(),
    nominal_theta=heli.NOMINAL_THETA, fidelities=("thesis", "lab"),
    input_labels=("u1 = Vf + Vb [V]", "u2 = Vf - Vb [V]"), disturbance_states=(1, 3, 5)))
