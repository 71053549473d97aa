"""Build the core objects of a scenario, run every scheme, and score the runs.

Every scheme of a scenario gets the same plant, reference, controller gains,
observer and adaptation gain: the comparison is about the estimator only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .core import placement
from .core.bank import EstimatorBank, NonlinearEstimatorBank
from .core.linearizing import LinearizingController, NonlinearLinearizingController
from .core.loop import Scheme, SimResult, ThetaSchedule, simulate
from .core.metrics import METRIC_KEYS, tracking_metrics
from .core.reference import make_reference
from .core.switching import SwitchingSelector
from .core.weights import SecondLevelWeights
from .plants.siso import MODELS
from .scenario import Scenario, ScenarioError, SchemeSpec
from .simulators.siso import SIMULATORS

__all__ = ["SchemeRun", "build_models", "build_scheme", "rows_for", "run_scenario"]


@dataclass
class SchemeRun:
    """One scheme's run and its score."""

    spec: SchemeSpec
    result: SimResult
    metrics: dict[str, Any]
    models0: np.ndarray
    hull: list[dict[str, Any]]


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
    except (ValueError, KeyError) as exc:
        raise ScenarioError(f"{scn.source}: scheme {spec.name!r}: {exc}") from None
    return Scheme(spec.name, bank, weights, selector, spec.label)


def build_controller(scn: Scenario, model: Any) -> Any:
    c = scn.common["controller"]
    try:
        if model.kind == "linear":
            return LinearizingController(model, c["c"], c.get("u_limit"),
                                         float(c.get("den_min", 1e-6)))
        return NonlinearLinearizingController(model, c["c"], c.get("u_limit"),
                                              float(scn.common.get("d_min", 0.05)),
                                              float(c.get("g_min", 1e-3)))
    except ValueError as exc:
        raise ScenarioError(f"{scn.source}: common.controller: {exc}") from None


def _run_one(scn: Scenario, spec: SchemeSpec) -> SchemeRun:
    model = MODELS[scn.plant](**scn.plant_options)
    plant = SIMULATORS[scn.plant]
    scheme = build_scheme(scn, spec, model)
    controller = build_controller(scn, model)
    reference = make_reference(scn.reference)
    order = model.gamma if model.kind == "linear" else model.n
    every = int(round(1.0 / (scn.rate_hz * scn.control_period)))
    res = simulate(plant, scn.x0, scheme, controller, reference, order, scn.horizon,
                   scn.control_period, ThetaSchedule(scn.theta0, scn.theta_changes),
                   scn.substeps, scn.noise_std, scn.seed, every,
                   continuous_control=scn.control_mode == "continuous")
    step = scn.reference.get("type") == "step"
    met = tracking_metrics(res.t, res.y, res.yd[:, 0], res.u, res.theta_c, res.theta_true,
                           scn.upper - scn.lower, scn.band, step)
    models0 = scheme.bank.theta0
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
    return SchemeRun(spec, res, met, models0, hull)


def run_scenario(scn: Scenario) -> list[SchemeRun]:
    """Run every scheme of a scenario (same plant, reference, gains and seed)."""
    return [_run_one(scn, spec) for spec in scn.schemes]


def _clean(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def rows_for(scn: Scenario, runs: list[SchemeRun]) -> list[dict[str, Any]]:
    """JSON rows ``{table, case, scheme, label, output, metrics, thesis, extra}``."""
    rows = []
    for r in runs:
        metrics = {k: _clean(r.metrics[k]) for k in METRIC_KEYS}
        extra = {k: _clean(r.metrics[k]) for k in ("ise_time", "iae_time", "ce_time")}
        extra.update(
            N=int(r.models0.shape[0]), kind=r.spec.kind, counters=_clean(r.result.counters),
            hull=[{**h, "distance": _clean(h["distance"])} for h in r.hull],
            wall_time_s=round(r.result.wall_time, 3), rate_hz=scn.rate_hz, band=scn.band,
            final_theta=_clean(r.result.theta_c[-1].tolist()),
        )
        rows.append({
            "table": scn.table, "case": scn.case, "scenario": scn.name,
            "scheme": r.spec.name, "label": r.spec.label, "output": "y",
            "metrics": metrics, "thesis": scn.thesis.get(r.spec.name), "extra": extra,
        })
    return rows
