"""Scenario files for the MIMO plants (TRMS): schema and validation.

Like the SISO scenarios (``scenario``) but with a plant given by its physical
constants and fidelity, one reference per output, the EKF settings, per-output
gains, and the thesis's figures per scheme and output. Unknown keys are
rejected; errors name the file, the key and what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .core.reference import MultiReference, make_reference
from .scenario import (
    _MODELS_KEYS,
    _WEIGHTS_KEYS,
    ScenarioError,
    SchemeSpec,
    _floats,
    _keys,
    _positive,
)

__all__ = ["MIMO_PLANTS", "MIMOScenario", "load_mimo_scenario"]

#: Output names of each MIMO plant.
MIMO_PLANTS = {"trms": ("pitch", "yaw"), "heli": ("elevation", "travel")}

_TOP_REQ = {"name", "plant", "reference", "horizon", "control_period", "common", "schemes",
            "box"}
_TOP_OPT = {"table", "case", "title", "seed", "metrics", "thesis", "notes", "ekf"}
_PLANT = ({"model"}, {"fidelity", "options", "changes", "x0", "faults"})
_CHANGE = ({"t", "scale"}, set())
_FAULT = ({"t", "stuck"}, {"duration"})
#: Encoder (measured joint) names of each MIMO plant, in the order of ``measure()``.
ENCODERS = {"trms": ("pitch", "yaw"), "heli": ("elevation", "pitch", "travel")}
#: State index of each output (for scoring the true output).
OUTPUT_STATES = {"trms": (0, 2), "heli": (0, 4)}
_EKF = (set(), {"Q", "R", "P0", "theta", "noise_time", "enabled"})
_COMMON = ({"controller", "adaptation_gain", "observer"}, set())
_CTRL = ({"gains"}, {"u_limit", "sigma_min", "freeze_when_saturated", "v_max", "z1_min"})
_SCHEME = ({"name", "kind", "models"}, {"label", "weights", "project_models"})


@dataclass
class MIMOScenario:
    """A validated MIMO scenario."""

    source: str
    name: str
    table: str | None
    case: str | None
    title: str
    plant: str
    outputs: tuple[str, ...]
    fidelity: str
    plant_options: dict[str, Any]
    changes: list[tuple[float, dict[str, float]]]
    references: dict[str, dict[str, Any]]
    horizon: float
    control_period: float
    seed: int
    rate_hz: float
    band: float
    lower: np.ndarray
    upper: np.ndarray
    gains: list[list[float]]
    u_limit: float
    sigma_min: float
    freeze_when_saturated: bool
    v_max: float
    z1_min: float
    observer_A: np.ndarray
    adaptation_gain: Any
    ekf: dict[str, Any]
    schemes: list[SchemeSpec]
    thesis: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    notes: str = ""
    #: stuck encoders: ``(t, duration, index in measure(), name)``
    encoder_faults: list[tuple[float, float, int, str]] = field(default_factory=list)

    def events(self) -> list[tuple[float, str]]:
        """Plant faults in time order, as ``(t, description)`` (for recovery metrics)."""
        ev = [(t, "scale " + ", ".join(f"{k} x{v:g}" for k, v in sc.items()))
              for t, sc in self.changes]
        for t, dur, _, name in self.encoder_faults:
            ev.append((t, f"{name} encoder stuck"))
            if math.isfinite(dur):
                ev.append((t + dur, f"{name} encoder free again"))
        return sorted(ev)

    def reference(self) -> MultiReference:
        return MultiReference(tuple(make_reference(self.references[o]) for o in self.outputs))


def _parse(raw: Any, src: str) -> MIMOScenario:
    d = _keys(raw, (_TOP_REQ, _TOP_OPT), "top level", src)
    pl = _keys(d["plant"], _PLANT, "plant", src)
    if pl["model"] not in MIMO_PLANTS:
        raise ScenarioError(f"{src}: plant.model: unknown MIMO plant {pl['model']!r}; "
                            f"expected one of {sorted(MIMO_PLANTS)}")
    outputs = MIMO_PLANTS[pl["model"]]
    fid = pl.get("fidelity", "thesis")
    if fid not in ("thesis", "lab"):
        raise ScenarioError(f"{src}: plant.fidelity: expected 'thesis' or 'lab', got {fid!r}")
    opts = pl.get("options", {}) or {}
    if not isinstance(opts, dict):
        raise ScenarioError(f"{src}: plant.options: expected a mapping")
    changes = []
    for i, ch in enumerate(pl.get("changes", []) or []):
        c = _keys(ch, _CHANGE, f"plant.changes[{i}]", src)
        t = _positive(c["t"], f"plant.changes[{i}].t", src)
        if not isinstance(c["scale"], dict) or not c["scale"]:
            raise ScenarioError(f"{src}: plant.changes[{i}].scale: expected a mapping "
                                "from constant names to factors")
        changes.append((t, {str(k): float(v) for k, v in c["scale"].items()}))
    faults = []
    for i, fl in enumerate(pl.get("faults", []) or []):
        f = _keys(fl, _FAULT, f"plant.faults[{i}]", src)
        t = _positive(f["t"], f"plant.faults[{i}].t", src)
        if f["stuck"] not in ENCODERS[pl["model"]]:
            raise ScenarioError(f"{src}: plant.faults[{i}].stuck: expected one of the encoders "
                                f"{ENCODERS[pl['model']]}, got {f['stuck']!r}")
        dur = _positive(f["duration"], f"plant.faults[{i}].duration", src) \
            if "duration" in f else math.inf
        faults.append((t, dur, ENCODERS[pl["model"]].index(f["stuck"]), str(f["stuck"])))
    refs = d["reference"]
    if not isinstance(refs, dict) or set(refs) != set(outputs):
        raise ScenarioError(f"{src}: reference: expected one reference per output {outputs}")
    for o in outputs:
        try:
            make_reference(refs[o])
        except (ValueError, AttributeError) as exc:
            raise ScenarioError(f"{src}: reference.{o}: {exc}") from None
    horizon = _positive(d["horizon"], "horizon", src)
    tc = _positive(d["control_period"], "control_period", src)
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{src}: seed: expected an integer >= 0")
    met = _keys(d.get("metrics", {}) or {}, (set(), {"rate_hz", "band"}), "metrics", src)
    rate = _positive(met.get("rate_hz", 1.0 / tc), "metrics.rate_hz", src)
    ratio = 1.0 / (rate * tc)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ScenarioError(f"{src}: metrics.rate_hz: {rate} Hz does not divide the control rate")
    band = _positive(met.get("band", 0.02), "metrics.band", src)
    box = _keys(d["box"], ({"lower", "upper"}, set()), "box", src)
    lower = _floats(box["lower"], "box.lower", src).reshape(-1)
    upper = _floats(box["upper"], "box.upper", src, lower.size).reshape(-1)
    if np.any(lower > upper):
        i = int(np.nonzero(lower > upper)[0][0])
        raise ScenarioError(f"{src}: box: lower[{i}] = {lower[i]} > upper[{i}] = {upper[i]}")
    common = _keys(d["common"], _COMMON, "common", src)
    ctrl = _keys(common["controller"], _CTRL, "common.controller", src)
    gains = ctrl["gains"]
    if not isinstance(gains, dict) or set(gains) != set(outputs):
        raise ScenarioError(f"{src}: common.controller.gains: expected gains per output {outputs}")
    glist = [[float(v) for v in gains[o]] for o in outputs]
    obs = _keys(common["observer"], ({"A"}, set()), "common.observer", src)
    A = _floats(obs["A"], "common.observer.A", src)
    ekf = _keys(d.get("ekf", {}) or {}, _EKF, "ekf", src)
    if ekf.get("theta", "nominal") not in ("nominal", "estimate"):
        raise ScenarioError(f"{src}: ekf.theta: expected 'nominal' or 'estimate'")
    schemes = []
    for i, s in enumerate(d["schemes"] or []):
        where = f"schemes[{i}]"
        s = _keys(s, _SCHEME, where, src)
        if s["kind"] not in ("mmtla", "single"):
            raise ScenarioError(f"{src}: {where}.kind: expected 'mmtla' or 'single'")
        m = s["models"]
        if not isinstance(m, dict) or m.get("type") not in _MODELS_KEYS:
            raise ScenarioError(f"{src}: {where}.models.type: expected one of "
                                f"{sorted(_MODELS_KEYS)}")
        _keys(m, _MODELS_KEYS[m["type"]], f"{where}.models", src)
        _keys(s.get("weights", {}) or {}, _WEIGHTS_KEYS, f"{where}.weights", src)
        schemes.append(SchemeSpec(str(s["name"]), s["kind"], str(s.get("label", s["name"])), m,
                                  s.get("weights", {}) or {}, {},
                                  bool(s.get("project_models", True))))
    if not schemes:
        raise ScenarioError(f"{src}: schemes: expected a non-empty list")
    thesis = d.get("thesis", {}) or {}
    for name, per in thesis.items():
        if name not in {s.name for s in schemes} or not isinstance(per, dict) \
                or set(per) - set(outputs):
            raise ScenarioError(f"{src}: thesis.{name}: expected a scheme name mapping to "
                                f"figures per output {outputs}")
    return MIMOScenario(
        source=src, name=str(d["name"]), table=d.get("table"), case=d.get("case"),
        title=str(d.get("title", d["name"])), plant=pl["model"], outputs=outputs, fidelity=fid,
        plant_options=opts, changes=changes, references=refs, horizon=horizon,
        control_period=tc, seed=seed, rate_hz=rate, band=band, lower=lower, upper=upper,
        gains=glist, u_limit=float(ctrl.get("u_limit", 2.5)),
        sigma_min=float(ctrl.get("sigma_min", 1e-3)),
        freeze_when_saturated=bool(ctrl.get("freeze_when_saturated", True)),
        v_max=float(ctrl.get("v_max", 24.0)), z1_min=float(ctrl.get("z1_min", 0.2)),
        observer_A=A, adaptation_gain=common["adaptation_gain"], ekf=ekf, schemes=schemes,
        thesis=thesis, notes=str(d.get("notes", "")), encoder_faults=faults,
    )


def load_mimo_scenario(path: str | Path) -> MIMOScenario:
    """Load and validate a MIMO scenario file."""
    p = Path(path)
    try:
        raw = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read scenario: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{p}: not valid YAML: {exc}") from None
    return _parse(raw, str(p))
