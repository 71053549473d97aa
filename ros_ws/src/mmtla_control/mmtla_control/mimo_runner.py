"""Run a MIMO scenario: plant (injected), EKF, scheme, controller; score per output.

The plant simulator is passed in by the caller (``make_plant``), so this module
does not import any simulator package: on a real rig there is none.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .core.bank import EstimatorBank
from .core.ekf import ContinuousDiscreteEKF
from .core.linearizing import DynamicExtensionController, MIMOLinearizingController
from .core.loop import MIMOResult, Scheme, simulate_mimo
from .core.metrics import METRIC_KEYS, recovery, tracking_metrics
from .core.placement import hull_distance
from .plants.heli import NOMINAL_THETA as HELI_NOMINAL
from .plants.heli import HeliModel
from .plants.trms import NOMINAL_THETA, TRMSModel
from .runner import _clean, build_models, build_weights
from .scenario import ScenarioError
from .scenario_mimo import OUTPUT_STATES, MIMOScenario

__all__ = ["MIMORun", "mimo_rows", "run_mimo"]

#: plant -> (controller-side model, nominal theta, measured states, reference order)
#: and which measured angles are the controlled outputs
MODELS = {"trms": (TRMSModel, NOMINAL_THETA, (0, 2), 3, (0, 1)),
          "heli": (HeliModel, HELI_NOMINAL, (0, 2, 4), 4, (0, 2))}


@dataclass
class MIMORun:
    spec: Any
    fidelity: str
    result: MIMOResult
    metrics: dict[str, dict[str, Any]]
    hull: dict[str, Any]


def _build(scn: MIMOScenario, spec: Any, model: Any) -> Scheme:
    models0 = build_models(scn, spec)  # type: ignore[arg-type]
    A = np.diag(scn.observer_A) if scn.observer_A.ndim == 1 else scn.observer_A
    try:
        bank = EstimatorBank(model, A, scn.adaptation_gain, scn.lower, scn.upper, models0,
                             project=spec.project_models)
        weights = None
        if spec.kind == "mmtla":
            weights = build_weights(bank.N, spec.weights)
        elif models0.shape[0] != 1:
            raise ValueError("a single model needs exactly one initial vector")
    except ValueError as exc:
        raise ScenarioError(f"{scn.source}: scheme {spec.name!r}: {exc}") from None
    return Scheme(spec.name, bank, weights, None, spec.label)


@dataclass
class MIMOParts:
    """The core objects of one scheme of a MIMO scenario (shared by nodes and runs)."""

    model: Any
    scheme: Scheme
    controller: Any
    observer: Any
    reference: Any
    nominal: np.ndarray
    measured: tuple[int, ...]
    order: int
    outputs: tuple[int, ...]


def build_parts(scn: MIMOScenario, spec: Any) -> MIMOParts:
    """Model, scheme, controller, EKF and reference of one scheme."""
    cls, nominal, measured, order, outputs = MODELS[scn.plant]
    model = cls()
    scheme = _build(scn, spec, model)
    try:
        if order == 4:
            controller: Any = DynamicExtensionController(
                model, scn.gains, scn.control_period, scn.v_max, scn.z1_min, scn.sigma_min)
        else:
            controller = MIMOLinearizingController(model, scn.gains, scn.u_limit, scn.sigma_min)
    except ValueError as exc:
        raise ScenarioError(f"{scn.source}: common.controller: {exc}") from None
    ek = scn.ekf
    observer = None
    if ek.get("enabled", True):
        try:
            observer = ContinuousDiscreteEKF(model, measured, ek.get("Q", 1.0 / 3.0),
                                             ek.get("R", 0.1 / 3.0), ek.get("P0", 1.0),
                                             ek.get("noise_time", "continuous"))
        except ValueError as exc:
            raise ScenarioError(f"{scn.source}: ekf: {exc}") from None
    return MIMOParts(model, scheme, controller, observer, scn.reference(), nominal, measured,
                     order, outputs)


def run_mimo(scn: MIMOScenario, spec: Any, make_plant: Callable[..., Any],
             fidelity: str | None = None) -> MIMORun:
    """Run one scheme of a MIMO scenario at the scenario's (or the given) fidelity."""
    fid = fidelity or scn.fidelity
    parts = build_parts(scn, spec)
    scheme, controller, observer = parts.scheme, parts.controller, parts.observer
    nominal, order, outputs = parts.nominal, parts.order, parts.outputs
    ek = scn.ekf
    plant = make_plant(scn, fid)
    every = int(round(1.0 / (scn.rate_hz * scn.control_period)))
    res = simulate_mimo(plant, scheme, controller, scn.reference(), order, scn.horizon,
                        scn.control_period, observer, ek.get("theta", "nominal"), nominal,
                        every, scn.freeze_when_saturated, outputs)
    metrics = {}
    for i, out in enumerate(scn.outputs):
        step = scn.references[out].get("type") == "step"
        metrics[out] = tracking_metrics(res.t, res.y[:, i], res.yd[:, i, 0], res.u[:, i],
                                        band=scn.band, step=step)
    hd = hull_distance(nominal, scheme.bank.theta0)
    return MIMORun(spec, fid, res, metrics, {"inside": hd.inside, "distance": hd.distance})


def _recovery(scn: MIMOScenario, r: MIMORun, out: str) -> dict[str, Any]:
    """Recovery of the true output from each plant fault (``{}`` without faults)."""
    events = scn.events()
    if not events:
        return {}
    i = scn.outputs.index(out)
    res = r.result
    y = res.x[:, OUTPUT_STATES[scn.plant][i]]
    yd = res.yd[:, i, 0]
    tol = scn.band * float(np.max(np.abs(yd)))
    return {"recovery": _clean(recovery(res.t, y - yd, events, tol))}


def mimo_rows(scn: MIMOScenario, runs: list[MIMORun]) -> list[dict[str, Any]]:
    """Rows in the ``mmtla-sim`` format, one per scheme, output and fidelity."""
    rows = []
    for r in runs:
        for out in scn.outputs:
            met = r.metrics[out]
            th = (scn.thesis.get(r.spec.name) or {}).get(out) if r.fidelity == "thesis" else None
            rows.append({
                "table": scn.table, "case": scn.case, "scenario": scn.name,
                "scheme": r.spec.name, "label": r.spec.label, "output": out,
                "fidelity": r.fidelity,
                "metrics": {k: _clean(met[k]) for k in METRIC_KEYS},
                "thesis": th,
                "extra": {
                    "kind": r.spec.kind, "N": int(r.result.theta_bank.shape[1]),
                    "counters": _clean(r.result.counters),
                    "hull": [{"theta": "nominal", "inside": r.hull["inside"],
                              "distance": _clean(r.hull["distance"])}],
                    "observer_rms_error": _clean(float(np.sqrt(np.mean(
                        (r.result.xhat - r.result.x) ** 2)))),
                    "wall_time_s": round(r.result.wall_time, 3),
                    "timing_s": {k: round(v, 3) for k, v in r.result.timing.items()},
                    "rate_hz": scn.rate_hz, "band": scn.band,
                    **{k: _clean(met[k]) for k in ("ise_time", "iae_time", "ce_time")},
                    **_recovery(scn, r, out),
                },
            })
    return rows
