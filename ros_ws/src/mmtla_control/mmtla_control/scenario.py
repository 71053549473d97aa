"""Scenario files: load and validate a YAML description of one experiment.

A scenario names the plant, the true parameters and their schedule of changes,
the parameter box, the reference, the gains shared by every scheme, the schemes
with their model placements, the horizon, steps, seed and the thesis's figures.
Unknown keys are rejected, never ignored; every error names the file, the key
and what was expected. See ``scenarios/*.yaml`` for the thesis cases.
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "Scenario",
    "ScenarioError",
    "SchemeSpec",
    "builtin_scenarios",
    "load_scenario",
    "resolve_scenario",
]


class ScenarioError(ValueError):
    """A scenario file that does not match the schema."""


_TOP_REQUIRED = {"name", "plant", "theta", "box", "reference", "horizon", "control_period",
                 "common", "schemes"}
_TOP_OPTIONAL = {"table", "case", "title", "substeps", "seed", "noise_std", "metrics",
                 "thesis", "notes", "control_mode"}
_PLANT_KEYS = ({"model"}, {"x0", "options"})
_THETA_KEYS = ({"initial"}, {"changes"})
_CHANGE_KEYS = ({"t", "value"}, set())
_BOX_KEYS = ({"lower", "upper"}, set())
_METRIC_KEYS = (set(), {"rate_hz", "band"})
_COMMON_KEYS = ({"controller", "adaptation_gain"}, {"observer", "d_min"})
_CONTROLLER_KEYS = ({"c"}, {"u_limit", "den_min", "g_min"})
_OBSERVER_KEYS = (set(), {"A", "lambdas", "Q"})
_SCHEME_KEYS = ({"name", "kind", "models"}, {"label", "weights", "switching",
                                              "project_models"})
_MODELS_KEYS = {
    "list": ({"type", "values"}, set()),
    "vertices": ({"type"}, set()),
    "grid": ({"type", "counts"}, set()),
    "qmc": ({"type", "n"}, {"method", "seed"}),
    "simplex": ({"type"}, set()),
}
_WEIGHTS_KEYS = (set(), {"gamma", "normalized", "w0", "eps", "method", "forgetting",
                         "iterations"})
_SWITCH_KEYS = ({"kappa"}, {"index", "alpha", "beta", "lambda", "G", "initial"})
SCHEME_KINDS = ("mmtla", "single", "switching")


def _keys(d: Any, spec: tuple[set[str], set[str]], where: str, src: str) -> dict[str, Any]:
    required, optional = spec
    if not isinstance(d, dict):
        raise ScenarioError(f"{src}: {where}: expected a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - required - optional)
    if unknown:
        raise ScenarioError(
            f"{src}: {where}: unknown key {unknown[0]!r}; expected one of "
            f"{sorted(required | optional)}")
    missing = sorted(required - set(d))
    if missing:
        raise ScenarioError(f"{src}: {where}: missing required key {missing[0]!r}")
    return d


def _floats(v: Any, where: str, src: str, size: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{src}: {where}: expected numbers, got {v!r}") from None
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{src}: {where}: numbers must be finite")
    if size is not None and a.reshape(-1).size != size:
        raise ScenarioError(f"{src}: {where}: expected {size} numbers, got {a.reshape(-1).size}")
    return a


def _positive(v: Any, where: str, src: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
        raise ScenarioError(f"{src}: {where}: expected a positive number, got {v!r}")
    return float(v)


@dataclass
class SchemeSpec:
    """One estimation scheme of a scenario."""

    name: str
    kind: str
    label: str
    models: dict[str, Any]
    weights: dict[str, Any] = field(default_factory=dict)
    switching: dict[str, Any] = field(default_factory=dict)
    project_models: bool = True


@dataclass
class Scenario:
    """A validated scenario (see module docstring)."""

    source: str
    name: str
    table: str | None
    case: str | None
    title: str
    plant: str
    plant_options: dict[str, Any]
    x0: np.ndarray
    theta0: np.ndarray
    theta_changes: list[tuple[float, np.ndarray]]
    lower: np.ndarray
    upper: np.ndarray
    reference: dict[str, Any]
    horizon: float
    control_period: float
    substeps: int
    seed: int
    noise_std: float
    rate_hz: float
    band: float
    common: dict[str, Any]
    schemes: list[SchemeSpec]
    thesis: dict[str, dict[str, Any]]
    notes: str = ""
    control_mode: str = "zoh"

    @property
    def p(self) -> int:
        return int(self.theta0.size)


def _parse(raw: Any, src: str) -> Scenario:
    from .plants.siso import MODELS

    d = _keys(raw, (_TOP_REQUIRED, _TOP_OPTIONAL), "top level", src)
    pl = _keys(d["plant"], _PLANT_KEYS, "plant", src)
    if pl["model"] not in MODELS:
        raise ScenarioError(f"{src}: plant.model: unknown plant {pl['model']!r}; "
                            f"expected one of {sorted(MODELS)}")
    model = MODELS[pl["model"]]
    n, p = model.n, model.p
    x0 = _floats(pl.get("x0", [0.0] * n), "plant.x0", src, n).reshape(-1)
    options = pl.get("options", {}) or {}
    if not isinstance(options, dict):
        raise ScenarioError(f"{src}: plant.options: expected a mapping")
    th = _keys(d["theta"], _THETA_KEYS, "theta", src)
    theta0 = _floats(th["initial"], "theta.initial", src, p).reshape(-1)
    changes = []
    for i, ch in enumerate(th.get("changes", []) or []):
        c = _keys(ch, _CHANGE_KEYS, f"theta.changes[{i}]", src)
        t = _positive(c["t"], f"theta.changes[{i}].t", src)
        changes.append((t, _floats(c["value"], f"theta.changes[{i}].value", src, p).reshape(-1)))
    box = _keys(d["box"], _BOX_KEYS, "box", src)
    lower = _floats(box["lower"], "box.lower", src, p).reshape(-1)
    upper = _floats(box["upper"], "box.upper", src, p).reshape(-1)
    if np.any(lower > upper):
        i = int(np.nonzero(lower > upper)[0][0])
        raise ScenarioError(f"{src}: box: lower[{i}] = {lower[i]} > upper[{i}] = {upper[i]}")
    for label, val in [("theta.initial", theta0)] + [(f"theta.changes[{i}].value", v)
                                                     for i, (_, v) in enumerate(changes)]:
        if np.any(val < lower) or np.any(val > upper):
            raise ScenarioError(f"{src}: {label}: true parameter {val.tolist()} is outside the box")
    ref = d["reference"]
    if not isinstance(ref, dict) or "type" not in ref:
        raise ScenarioError(f"{src}: reference: expected a mapping with a 'type'")
    from .core.reference import make_reference

    try:
        make_reference(ref)
    except ValueError as exc:
        raise ScenarioError(f"{src}: reference: {exc}") from None
    horizon = _positive(d["horizon"], "horizon", src)
    tc = _positive(d["control_period"], "control_period", src)
    substeps = d.get("substeps", 1)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ScenarioError(f"{src}: substeps: expected an integer >= 1, got {substeps!r}")
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{src}: seed: expected an integer >= 0, got {seed!r}")
    noise = d.get("noise_std", 0.0)
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or noise < 0:
        raise ScenarioError(f"{src}: noise_std: expected a number >= 0, got {noise!r}")
    mode = d.get("control_mode", "zoh")
    if mode not in ("zoh", "continuous"):
        raise ScenarioError(f"{src}: control_mode: expected 'zoh' or 'continuous', got {mode!r}")
    met = _keys(d.get("metrics", {}) or {}, _METRIC_KEYS, "metrics", src)
    rate = _positive(met.get("rate_hz", 100.0), "metrics.rate_hz", src)
    band = _positive(met.get("band", 0.02), "metrics.band", src)
    ratio = 1.0 / (rate * tc)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ScenarioError(f"{src}: metrics.rate_hz: {rate} Hz is not an integer divisor of "
                            f"the control rate {1.0 / tc:g} Hz")
    common = _keys(d["common"], _COMMON_KEYS, "common", src)
    _keys(common["controller"], _CONTROLLER_KEYS, "common.controller", src)
    _keys(common.get("observer", {}) or {}, _OBSERVER_KEYS, "common.observer", src)
    schemes = []
    raw_schemes = d["schemes"]
    if not isinstance(raw_schemes, list) or not raw_schemes:
        raise ScenarioError(f"{src}: schemes: expected a non-empty list")
    for i, s in enumerate(raw_schemes):
        where = f"schemes[{i}]"
        s = _keys(s, _SCHEME_KEYS, where, src)
        if s["kind"] not in SCHEME_KINDS:
            raise ScenarioError(f"{src}: {where}.kind: expected one of {SCHEME_KINDS}, "
                                f"got {s['kind']!r}")
        m = s["models"]
        if not isinstance(m, dict) or m.get("type") not in _MODELS_KEYS:
            raise ScenarioError(f"{src}: {where}.models.type: expected one of "
                                f"{sorted(_MODELS_KEYS)}")
        _keys(m, _MODELS_KEYS[m["type"]], f"{where}.models", src)
        _keys(s.get("weights", {}) or {}, _WEIGHTS_KEYS, f"{where}.weights", src)
        if s["kind"] == "switching":
            _keys(s.get("switching"), _SWITCH_KEYS, f"{where}.switching", src)
        elif s.get("switching"):
            raise ScenarioError(f"{src}: {where}.switching: only for kind 'switching'")
        if s["kind"] != "mmtla" and s.get("weights"):
            raise ScenarioError(f"{src}: {where}.weights: only for kind 'mmtla'")
        proj = s.get("project_models", True)
        if not isinstance(proj, bool):
            raise ScenarioError(f"{src}: {where}.project_models: expected true or false")
        schemes.append(SchemeSpec(str(s["name"]), s["kind"], str(s.get("label", s["name"])),
                                  m, s.get("weights", {}) or {}, s.get("switching", {}) or {},
                                  proj))
    names = [s.name for s in schemes]
    if len(set(names)) != len(names):
        raise ScenarioError(f"{src}: schemes: scheme names must be unique, got {names}")
    thesis = d.get("thesis", {}) or {}
    if not isinstance(thesis, dict) or set(thesis) - set(names):
        raise ScenarioError(f"{src}: thesis: expected a mapping from scheme names {names}")
    return Scenario(
        source=src, name=str(d["name"]), table=d.get("table"), case=d.get("case"),
        title=str(d.get("title", d["name"])), plant=pl["model"], plant_options=options,
        x0=x0, theta0=theta0, theta_changes=changes, lower=lower, upper=upper,
        reference=ref, horizon=horizon, control_period=tc, substeps=substeps, seed=seed,
        noise_std=float(noise), rate_hz=rate, band=band, common=common, schemes=schemes,
        thesis=thesis, notes=str(d.get("notes", "")), control_mode=mode,
    )


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file; raise :class:`ScenarioError` on any schema error."""
    p = Path(path)
    try:
        raw = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read scenario: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{p}: not valid YAML: {exc}") from None
    return _parse(raw, str(p))


def builtin_scenarios() -> dict[str, Path]:
    """The scenario files shipped with the package, by name (file stem)."""
    root = importlib.resources.files("mmtla_control") / "scenarios"
    return {Path(str(f)).stem: Path(str(f)) for f in root.iterdir() if str(f).endswith(".yaml")}


def resolve_scenario(name_or_path: str) -> Path:
    """A path to an existing file, or the name of a shipped scenario."""
    p = Path(name_or_path)
    if p.exists():
        return p
    shipped = builtin_scenarios()
    if name_or_path in shipped:
        return shipped[name_or_path]
    raise ScenarioError(f"{name_or_path}: no such file and no shipped scenario of that name "
                        f"(shipped: {sorted(shipped)})")
