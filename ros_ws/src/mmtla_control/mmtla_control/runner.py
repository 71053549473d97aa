"""Build the core objects of a scenario, run every scheme, and score the runs: any plant.

Every scheme of a scenario gets the same plant, reference, controller gains,
observer and adaptation gain: the comparison is about the estimator only. The
plant's facts and factories come from its registry entry (``registry.PLANTS``);
the simulator is imported only when a run needs it (``PlantSpec.make_plant``, or
one passed in as ``make_plant``), so that the nodes of a real rig, which build
their parts with :func:`build_parts`, import no simulator package.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .core import placement
from .core.bank import EstimatorBank, NonlinearEstimatorBank
from .core.compiled_loop import simulate_mimo_fast
from .core.jump import JumpAwareScheme, JumpSettings
from .core.loop import MIMOResult, Scheme, SimResult, ThetaSchedule, simulate
from .core.metrics import METRIC_KEYS, recovery, square_edges, tracking_metrics
from .core.recovery_window import RecoveryWindowController
from .core.switching import SwitchingSelector
from .core.weights import SecondLevelWeights
from .scenario import Scenario, ScenarioError, SchemeSpec

__all__ = ["Parts", "SchemeRun", "build_controller", "build_models", "build_parts",
           "build_scheme", "build_weights", "reference_edges", "rows_for", "run_scenario",
           "run_scheme"]


@dataclass
class SchemeRun:
    """One scheme's run and its score.

    ``metrics`` holds the tracking metrics per output; ``fidelity`` is the simulator's
    fidelity level (``None`` for a plant of one level).
    """

    spec: SchemeSpec
    result: SimResult | MIMOResult
    metrics: dict[str, dict[str, Any]]
    models0: np.ndarray
    hull: list[dict[str, Any]]
    fidelity: str | None = None


def build_models(scn: Scenario, spec: SchemeSpec) -> np.ndarray:
    """Initial model placement (N, p) of a scheme."""
    m = spec.models
    lo, hi = scn.lower, scn.upper
    kind = m["type"]
    try:
        if kind == "list":
            return placement.explicit(m["values"], lo, hi)
        if kind == "vertices":
            return placement.box_vertices(lo, hi)
        if kind == "grid":
            return placement.grid(lo, hi, m["counts"])
        if kind == "qmc":
            return placement.low_discrepancy(lo, hi, int(m["n"]), m.get("method", "sobol"),
                                             int(m.get("seed", scn.seed)))
        if kind == "simplex":
            return placement.enclosing_simplex(lo, hi)
    except ValueError as exc:
        raise ScenarioError(f"{scn.source}: scheme {spec.name!r} models: {exc}") from None
    raise ScenarioError(f"{scn.source}: scheme {spec.name!r}: unknown placement {kind!r}")


def build_weights(N: int, w: dict[str, Any]) -> SecondLevelWeights:
    """Second-level weights from a scheme's ``weights`` mapping (defaults as documented)."""
    return SecondLevelWeights(
        N, float(w.get("gamma", 1.0)), w.get("w0"), bool(w.get("normalized", True)),
        float(w.get("eps", 1e-6)), str(w.get("method", "gradient")),
        float(w.get("forgetting", 1.0)), int(w.get("iterations", 20)))


def build_scheme(scn: Scenario, spec: SchemeSpec, model: Any) -> Scheme:
    """The bank plus weights or selector of one scheme."""
    models0 = build_models(scn, spec)
    if spec.kind == "single" and models0.shape[0] != 1:
        raise ScenarioError(f"{scn.source}: scheme {spec.name!r}: a single model needs "
                            f"exactly one initial vector, got {models0.shape[0]}")
    lo, hi = scn.lower, scn.upper
    if spec.models["type"] == "simplex":
        lo, hi = models0.min(axis=0), models0.max(axis=0)
    common = scn.common
    if spec.offset_free is not None and spec.offset_free.adaptation_gain is not None:
        # the new scheme's own first-level gain (core.offset_free.OffsetFreeSettings)
        common = {**common, "adaptation_gain": spec.offset_free.adaptation_gain}
    obs = common.get("observer", {}) or {}
    adapt = spec.kind != "switching"
    project = bool(spec.project_models)
    try:
        if model.kind == "linear":
            A = np.asarray(obs.get("A", [-1.0] * model.n), dtype=float)
            A = np.diag(A) if A.ndim == 1 else A
            bank: EstimatorBank | NonlinearEstimatorBank = EstimatorBank(
                model, A, common["adaptation_gain"], lo, hi, models0, obs.get("Q"), adapt=adapt,
                project=project)
        else:
            lam = obs.get("lambdas", [-1.0] * model.n)
            bank = NonlinearEstimatorBank(model, lam, common["adaptation_gain"], lo, hi,
                                          models0, float(common.get("d_min", 0.05)), adapt=adapt,
                                          project=project)
        weights = selector = None
        if spec.kind == "mmtla":
            weights = build_weights(bank.N, spec.weights)
        elif spec.kind == "switching":
            sw = spec.switching
            selector = SwitchingSelector(
                bank.N, model.n, float(sw["kappa"]), sw.get("G"),
                sw.get("index", "instantaneous"), float(sw.get("alpha", 1.0)),
                float(sw.get("beta", 0.0)), float(sw.get("lambda", 1.0)),
                int(sw.get("initial", 0)))
        if spec.jump_aware is not None and weights is not None:
            return JumpAwareScheme(spec.name, bank, weights,
                                   JumpSettings.from_mapping(spec.jump_aware), spec.label)
    except (ValueError, KeyError) as exc:
        raise ScenarioError(f"{scn.source}: scheme {spec.name!r}: {exc}") from None
    return Scheme(spec.name, bank, weights, selector, spec.label)


def build_controller(scn: Scenario, model: Any) -> Any:
    """The plant's controller from ``common.controller`` (``PlantSpec.controller``)."""
    try:
        return scn.spec.controller(scn, model)
    except ValueError as exc:
        raise ScenarioError(f"{scn.source}: common.controller: {exc}") from None


@dataclass
class Parts:
    """The core objects of one scheme of a scenario (shared by the runs and the nodes).

    ``observer`` is the plant's EKF (``None`` without one), ``nominal`` its nominal
    parameters, ``measured`` the measured state indices, ``order`` the reference order and
    ``outputs`` the index in ``measure()`` of each controlled output.
    """

    model: Any
    scheme: Scheme
    controller: Any
    observer: Any
    reference: Any
    nominal: np.ndarray | None
    measured: tuple[int, ...]
    order: int
    outputs: tuple[int, ...]


def build_parts(scn: Scenario, spec: SchemeSpec) -> Parts:
    """Model, scheme, controller, observer and reference of one scheme."""
    plant = scn.spec
    model = plant.model(scn.plant_options)
    scheme = build_scheme(scn, spec, model)
    controller = build_controller(scn, model)
    observer = None
    if plant.ekf is not None:
        try:
            observer = plant.ekf(scn, model)
        except ValueError as exc:
            raise ScenarioError(f"{scn.source}: ekf: {exc}") from None
    if spec.offset_free is not None:
        observer, controller = _offset_free(scn, spec, model, observer, controller)
    if spec.recovery_window is not None:
        controller = RecoveryWindowController(controller, spec.recovery_window, scheme,
                                              scn.control_period)
    return Parts(model, scheme, controller, observer, scn.make_reference(),
                 plant.nominal_theta, plant.measured_states, plant.order,
                 plant.output_joints if plant.joints else ())


def reference_edges(ref: dict[str, Any], horizon: float) -> list[float] | None:
    """Edges of a reference's command for ``ts_edge``: a step's instant, a square's
    half periods; ``None`` for a reference without edges (a sine)."""
    kind = ref.get("type")
    if kind == "step":
        return [float(ref.get("t0", 0.0))]
    if kind == "square":
        return square_edges(float(ref["period"]), horizon)
    return None


def _offset_free(scn: Scenario, spec: SchemeSpec, model: Any, observer: Any,
                 controller: Any) -> tuple[Any, Any]:
    """The offset-free option of a scheme (``core.offset_free``): the EKF with disturbance
    states in place of the plant's, and/or the controller with output integrators."""
    from .core.offset_free import OffsetFreeController, disturbance_observer, start_at

    off, where = spec.offset_free, f"{scn.source}: scheme {spec.name!r}: offset_free"
    try:
        if off.disturbance is not None:
            if observer is None:
                raise ValueError("disturbance states need the EKF (ekf.enabled is false)")
            ek = scn.ekf
            observer = disturbance_observer(
                model, scn.spec.measured_states, off.disturbance, ek.get("Q", 1.0 / 3.0),
                ek.get("R", 0.1 / 3.0), ek.get("P0", 1.0), ek.get("noise_time", "continuous"))
        if off.sigma_min is not None:
            controller.sigma_min = off.sigma_min  # the nodes declare it from here
        if off.start == "nominal":
            if scn.spec.nominal_theta is None:
                raise ValueError("start: nominal needs the plant's nominal theta")
            controller = start_at(controller, scn.spec.nominal_theta)
        if off.integral is not None:
            # the pivot-directional anti-windup needs the per-input limit of a static law
            controller = OffsetFreeController(controller, off.integral, scn.control_period,
                                              getattr(controller, "u_limit", None))
    except ValueError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    return observer, controller


def _run_siso(scn: Scenario, spec: SchemeSpec, parts: Parts, plant: Any) -> SchemeRun:
    """A single-input plant: the true parameters are given, the state is measured."""
    every = int(round(1.0 / (scn.rate_hz * scn.control_period)))
    res = simulate(plant, scn.x0, parts.scheme, parts.controller, parts.reference, parts.order,
                   scn.horizon, scn.control_period, ThetaSchedule(scn.theta0, scn.theta_changes),
                   scn.substeps, scn.noise_std, scn.seed, every,
                   continuous_control=scn.control_mode == "continuous")
    if isinstance(parts.controller, RecoveryWindowController):
        res.counters["recovery_window_periods"] = parts.controller.periods
    step = scn.reference.get("type") == "step"
    met = tracking_metrics(res.t, res.y, res.yd[:, 0], res.u, res.theta_c, res.theta_true,
                           scn.upper - scn.lower, scn.band, step,
                           reference_edges(scn.reference, scn.horizon))
    models0 = parts.scheme.bank.theta0
    hull = []
    for label, th in [("initial", scn.theta0)] + [(f"after t={t:g}", v)
                                                 for t, v in scn.theta_changes]:
        hd = placement.hull_distance(th, models0)
        hull.append({"theta": label, "inside": hd.inside, "distance": hd.distance})
    # Where the first-level models are when the parameter jumps: after the models
    # have converged their hull has collapsed onto the old value (Theorem 3.2 is
    # about the initial hull only), which decides how much the second level can do.
    for t, v in scn.theta_changes:
        i = max(0, int(np.searchsorted(res.t, t)) - 1)
        hd = placement.hull_distance(v, res.theta_bank[i])
        hull.append({"theta": f"new value vs models at t={t:g}", "inside": hd.inside,
                     "distance": hd.distance})
    return SchemeRun(spec, res, {scn.outputs[0]: met}, models0, hull)


def _run_rig(scn: Scenario, spec: SchemeSpec, parts: Parts, plant: Any,
             fidelity: str) -> SchemeRun:
    """A laboratory rig: encoders, the EKF's estimate, constants scaled at a time."""
    every = int(round(1.0 / (scn.rate_hz * scn.control_period)))
    # the whole horizon in one compiled call where it covers the configuration (the
    # thesis's schemes), equal to simulate_mimo to the bit; simulate_mimo otherwise
    res = simulate_mimo_fast(plant, parts.scheme, parts.controller, scn.make_reference(),
                             parts.order, scn.horizon, scn.control_period, parts.observer,
                             scn.ekf.get("theta", "nominal"), parts.nominal, every,
                             scn.freeze_when_saturated, parts.outputs)
    metrics = {}
    for i, out in enumerate(scn.outputs):
        step = scn.references[out].get("type") == "step"
        metrics[out] = tracking_metrics(res.t, res.y[:, i], res.yd[:, i, 0], res.u[:, i],
                                        band=scn.band, step=step,
                                        edges=reference_edges(scn.references[out], scn.horizon))
    hd = placement.hull_distance(parts.nominal, parts.scheme.bank.theta0)
    return SchemeRun(spec, res, metrics, parts.scheme.bank.theta0,
                     [{"theta": "nominal", "inside": hd.inside, "distance": hd.distance}],
                     fidelity)


def run_scheme(scn: Scenario, spec: SchemeSpec, fidelity: str | None = None,
               make_plant: Callable[[Scenario, str | None], Any] | None = None,
               parts: Parts | None = None) -> SchemeRun:
    """Run one scheme of a scenario against its simulator.

    Parameters
    ----------
    fidelity : str, optional
        The simulator's fidelity level (default: the scenario's; ignored by a plant of
        one level).
    make_plant : callable, optional
        ``make_plant(scenario, fidelity)``; default: the plant's registered simulator.
    parts : Parts, optional
        The scheme's parts as :func:`build_parts` makes them, possibly altered (a probe's
        own selector); default: built from ``spec``.
    """
    if parts is None:
        parts = build_parts(scn, spec)
    make = make_plant or scn.spec.make_plant
    if scn.spec.loop == "siso":
        return _run_siso(scn, spec, parts, make(scn, None))
    fid = fidelity or scn.fidelity or ""
    return _run_rig(scn, spec, parts, make(scn, fid), fid)


def run_scenario(scn: Scenario, fidelities: Sequence[str | None] = (None,)) -> list[SchemeRun]:
    """Run every scheme of a scenario (same plant, reference, gains and seed), at each of
    ``fidelities`` (``None``: the scenario's), fidelity by fidelity."""
    return [run_scheme(scn, spec, f) for f in fidelities for spec in scn.schemes]


def _clean(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def _recovery(scn: Scenario, r: SchemeRun, out: str) -> dict[str, Any]:
    """Recovery of the true output from each plant fault (``{}`` without faults)."""
    events = scn.events()
    if not events:
        return {}
    i = scn.outputs.index(out)
    res = r.result
    y = res.x[:, scn.spec.output_states[i]]
    yd = res.yd[:, i, 0]
    tol = scn.band * float(np.max(np.abs(yd)))
    return {"recovery": _clean(recovery(res.t, y - yd, events, tol))}


def _extra(scn: Scenario, r: SchemeRun, out: str) -> dict[str, Any]:
    """The row's ``extra``: counters, hull, timing and the plant's own figures."""
    met, res = r.metrics[out], r.result
    hull = [{**h, "distance": _clean(h["distance"])} for h in r.hull]
    times = {k: _clean(met[k]) for k in ("ise_time", "iae_time", "ce_time")}
    # jump-aware rows say which settings their counters come from
    jump = ({} if r.spec.jump_aware is None else
            {"jump_aware": _clean(JumpSettings.from_mapping(r.spec.jump_aware).as_dict())})
    if r.spec.recovery_window is not None:
        jump["recovery_window"] = _clean(r.spec.recovery_window.as_dict())
    if isinstance(res, SimResult):
        return {**times, "N": int(r.models0.shape[0]), "kind": r.spec.kind,
                "counters": _clean(res.counters), "hull": hull,
                "wall_time_s": round(res.wall_time, 3), "rate_hz": scn.rate_hz,
                "band": scn.band, "final_theta": _clean(res.theta_c[-1].tolist()), **jump}
    return {"kind": r.spec.kind, "N": int(res.theta_bank.shape[1]),
            "counters": _clean(res.counters), "hull": hull,
            "observer_rms_error": _clean(float(np.sqrt(np.mean((res.xhat - res.x) ** 2)))),
            "wall_time_s": round(res.wall_time, 3),
            "timing_s": {k: round(v, 3) for k, v in res.timing.items()},
            "rate_hz": scn.rate_hz, "band": scn.band, **times, **_recovery(scn, r, out), **jump}


def rows_for(scn: Scenario, runs: list[SchemeRun]) -> list[dict[str, Any]]:
    """JSON rows ``{table, case, scenario, scheme, label, output, [fidelity,] metrics,
    thesis, extra}``, one per run and output (``fidelity`` for a plant of several levels;
    the thesis's figures only at the ``thesis`` level)."""
    rows = []
    for r in runs:
        for out in scn.outputs:
            row: dict[str, Any] = {
                "table": scn.table, "case": scn.case, "scenario": scn.name,
                "scheme": r.spec.name, "label": r.spec.label, "output": out}
            if r.fidelity is not None:
                row["fidelity"] = r.fidelity
            row["metrics"] = {k: _clean(r.metrics[out][k]) for k in METRIC_KEYS}
            row["thesis"] = (scn.thesis_for(r.spec.name, out)
                             if r.fidelity in (None, "thesis") else None)
            row["extra"] = _extra(scn, r, out)
            rows.append(row)
    return rows
