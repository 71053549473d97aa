"""Scenario files: load and validate a YAML description of one experiment, any plant.

A scenario names the plant (an entry of :data:`registry.PLANTS`), the parameter
box, the reference (one per output), the gains shared by every scheme, the
schemes with their model placements, the horizon, control period, seed and the
thesis's figures. The plant's entry adds its own sections: the single-input
plants take the true parameters and their schedule of changes (``theta``), the
rigs a fidelity, constants changed by a factor, stuck encoders and the EKF
(``ekf``). Unknown keys are rejected, never ignored; every error names the file,
the key and what was expected. See ``scenarios/*.yaml`` for the thesis cases.
"""

from __future__ import annotations

import importlib.resources
import math
from collections.abc import Set
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .core.jump import JumpSettings
from .core.reference import MultiReference, make_reference
from .registry import PLANTS, PlantSpec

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


#: top-level keys of every scenario; each plant adds its own (``registry.Schema.top``)
_TOP_REQUIRED = {"name", "plant", "reference", "horizon", "control_period", "common",
                 "schemes", "box"}
_TOP_OPTIONAL = {"table", "case", "title", "seed", "metrics", "thesis", "notes"}
_THETA_KEYS = ({"initial"}, {"changes"})
_CHANGE_KEYS = ({"t", "value"}, set())
_SCALE_KEYS = ({"t", "scale"}, set())
_FAULT_KEYS = ({"t", "stuck"}, {"duration"})
_BOX_KEYS = ({"lower", "upper"}, set())
_METRIC_KEYS = (set(), {"rate_hz", "band"})
_SCHEME_REQUIRED = {"name", "kind", "models"}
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
#: every scheme kind some plant's loop runs (``registry.Schema.scheme_kinds``: which ones)
SCHEME_KINDS = ("mmtla", "single", "switching")

Spec = tuple[Set[str], Set[str]]


def _keys(d: Any, spec: Spec, where: str, src: str) -> dict[str, Any]:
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
    #: Jump-aware MMTLA's settings (``core.jump.JumpSettings``); ``None``: thesis-exact.
    jump_aware: dict[str, Any] | None = None
    #: the offset-free option (``core.offset_free.OffsetFreeSettings``), ``None`` without
    offset_free: Any = None
    #: the recovery window after a detection and/or at the start-up
    #: (``core.recovery_window.RecoveryWindow``),
    #: ``None`` without
    recovery_window: Any = None


@dataclass
class Scenario:
    """A validated scenario of any registered plant (see module docstring).

    The plant's facts are in :attr:`spec` (``registry.PLANTS[plant]``). The single-input
    plants give the true parameters (``theta0``, ``theta_changes``) and the initial state;
    the rigs give a fidelity, constants changed by a factor (``changes``), stuck encoders
    (``encoder_faults``) and the EKF settings (``ekf``); what a plant does not use keeps
    its empty default.
    """

    source: str
    name: str
    table: str | None
    case: str | None
    title: str
    plant: str
    outputs: tuple[str, ...]
    plant_options: dict[str, Any]
    lower: np.ndarray
    upper: np.ndarray
    #: reference of each output (``core.reference.make_reference`` specifications)
    references: dict[str, dict[str, Any]]
    horizon: float
    control_period: float
    seed: int
    rate_hz: float
    band: float
    #: the ``common`` section as written
    common: dict[str, Any]
    #: ``common.controller`` with the plant's defaults filled in
    controller: dict[str, Any]
    schemes: list[SchemeSpec]
    #: the thesis's figures: per scheme, per output for a plant of several outputs
    thesis: dict[str, Any]
    notes: str = ""
    x0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    theta0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    theta_changes: list[tuple[float, np.ndarray]] = field(default_factory=list)
    substeps: int = 1
    noise_std: float = 0.0
    control_mode: str = "zoh"
    fidelity: str | None = None
    #: constants of the rig scaled at a time: ``(t, {name: factor})``
    changes: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    #: stuck encoders: ``(t, duration, index in measure(), name)``
    encoder_faults: list[tuple[float, float, int, str]] = field(default_factory=list)
    ekf: dict[str, Any] = field(default_factory=dict)

    @property
    def spec(self) -> PlantSpec:
        """The plant's registry entry."""
        return PLANTS[self.plant]

    @property
    def p(self) -> int:
        """Number of unknown parameters."""
        return int(self.lower.size)

    @property
    def reference(self) -> dict[str, Any]:
        """The reference of a single-output plant (its one entry of :attr:`references`)."""
        if len(self.outputs) != 1:
            raise AttributeError(f"{self.source}: a plant of outputs {self.outputs} has one "
                                 "reference per output (Scenario.references)")
        return self.references[self.outputs[0]]

    def make_reference(self) -> Any:
        """The reference signal: a ``Reference`` for one output, a ``MultiReference`` else."""
        if len(self.outputs) == 1:
            return make_reference(self.reference)
        return MultiReference(tuple(make_reference(self.references[o]) for o in self.outputs))

    def thesis_for(self, scheme: str, output: str) -> dict[str, Any] | None:
        """The thesis's figures of one scheme and output (``None``: the thesis has none)."""
        if len(self.outputs) == 1:
            return self.thesis.get(scheme)
        return (self.thesis.get(scheme) or {}).get(output)

    @property
    def adaptation_gain(self) -> Any:
        return self.common["adaptation_gain"]

    @property
    def observer_A(self) -> np.ndarray:
        """The observer matrix of ``common.observer.A`` (a diagonal as a vector)."""
        return np.asarray((self.common.get("observer") or {})["A"], dtype=float)

    @property
    def gains(self) -> list[list[float]]:
        """Virtual-input gains per output (``common.controller.gains``)."""
        g = self.controller["gains"]
        return [[float(v) for v in g[o]] for o in self.outputs]

    @property
    def u_limit(self) -> float:
        return float(self.controller["u_limit"])

    @property
    def sigma_min(self) -> float:
        return float(self.controller["sigma_min"])

    @property
    def freeze_when_saturated(self) -> bool:
        return bool(self.controller.get("freeze_when_saturated", False))

    @property
    def v_max(self) -> float:
        return float(self.controller["v_max"])

    @property
    def z1_min(self) -> float:
        return float(self.controller["z1_min"])

    def events(self) -> list[tuple[float, str]]:
        """Plant faults in time order, as ``(t, description)`` (for recovery metrics)."""
        ev = [(t, "scale " + ", ".join(f"{k} x{v:g}" for k, v in sc.items()))
              for t, sc in self.changes]
        for t, dur, _, name in self.encoder_faults:
            ev.append((t, f"{name} encoder stuck"))
            if math.isfinite(dur):
                ev.append((t + dur, f"{name} encoder free again"))
        return sorted(ev)


def _plant_of(raw: Any, src: str) -> PlantSpec:
    """The registry entry the file's ``plant.model`` names (checked before the top level's
    keys, which depend on it)."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{src}: top level: expected a mapping, got {type(raw).__name__}")
    pl = raw.get("plant")
    if not isinstance(pl, dict) or "model" not in pl:
        _keys(raw, (_TOP_REQUIRED, set(raw)), "top level", src)
        _keys(pl, ({"model"}, set(pl) if isinstance(pl, dict) else set()), "plant", src)
    if pl["model"] not in PLANTS:
        raise ScenarioError(f"{src}: plant.model: unknown plant {pl['model']!r}; "
                            f"expected one of {sorted(PLANTS)}")
    return PLANTS[pl["model"]]


def _true_theta(d: dict[str, Any], p: int, src: str
                ) -> tuple[np.ndarray, list[tuple[float, np.ndarray]]]:
    th = _keys(d["theta"], _THETA_KEYS, "theta", src)
    theta0 = _floats(th["initial"], "theta.initial", src, p).reshape(-1)
    changes = []
    for i, ch in enumerate(th.get("changes", []) or []):
        c = _keys(ch, _CHANGE_KEYS, f"theta.changes[{i}]", src)
        t = _positive(c["t"], f"theta.changes[{i}].t", src)
        changes.append((t, _floats(c["value"], f"theta.changes[{i}].value", src, p).reshape(-1)))
    return theta0, changes


def _rig(pl: dict[str, Any], spec: PlantSpec, src: str) -> dict[str, Any]:
    """Fidelity, scaled constants and stuck encoders of a rig's ``plant`` section."""
    fid = pl.get("fidelity", spec.fidelities[0])
    if fid not in spec.fidelities:
        raise ScenarioError(f"{src}: plant.fidelity: expected one of {spec.fidelities}, "
                            f"got {fid!r}")
    changes = []
    for i, ch in enumerate(pl.get("changes", []) or []):
        c = _keys(ch, _SCALE_KEYS, f"plant.changes[{i}]", src)
        t = _positive(c["t"], f"plant.changes[{i}].t", src)
        if not isinstance(c["scale"], dict) or not c["scale"]:
            raise ScenarioError(f"{src}: plant.changes[{i}].scale: expected a mapping "
                                "from constant names to factors")
        changes.append((t, {str(k): float(v) for k, v in c["scale"].items()}))
    faults = []
    for i, fl in enumerate(pl.get("faults", []) or []):
        f = _keys(fl, _FAULT_KEYS, f"plant.faults[{i}]", src)
        t = _positive(f["t"], f"plant.faults[{i}].t", src)
        if f["stuck"] not in spec.joints:
            raise ScenarioError(f"{src}: plant.faults[{i}].stuck: expected one of the encoders "
                                f"{spec.joints}, got {f['stuck']!r}")
        dur = _positive(f["duration"], f"plant.faults[{i}].duration", src) \
            if "duration" in f else math.inf
        faults.append((t, dur, spec.joints.index(f["stuck"]), str(f["stuck"])))
    return {"fidelity": fid, "changes": changes, "encoder_faults": faults}


def _references(ref: Any, outputs: tuple[str, ...], src: str) -> dict[str, dict[str, Any]]:
    """One reference for a single-output plant, one per output otherwise."""
    if len(outputs) == 1:
        if not isinstance(ref, dict) or "type" not in ref:
            raise ScenarioError(f"{src}: reference: expected a mapping with a 'type'")
        refs = {outputs[0]: ref}
    elif not isinstance(ref, dict) or set(ref) != set(outputs):
        raise ScenarioError(f"{src}: reference: expected one reference per output {outputs}")
    else:
        refs = ref
    for o in outputs:
        try:
            make_reference(refs[o])
        except (ValueError, AttributeError) as exc:
            where = "reference" if len(outputs) == 1 else f"reference.{o}"
            raise ScenarioError(f"{src}: {where}: {exc}") from None
    return refs


def _scheme(s: Any, i: int, spec: PlantSpec, src: str) -> SchemeSpec:
    where = f"schemes[{i}]"
    kinds = spec.schema.scheme_kinds
    # jump-aware re-seeding is an option of every mmtla scheme, whatever the plant
    optional = spec.schema.scheme_optional | ({"jump_aware"} if "mmtla" in kinds else set())
    s = _keys(s, (_SCHEME_REQUIRED, optional), where, src)
    if s["kind"] not in kinds:
        raise ScenarioError(f"{src}: {where}.kind: expected one of {kinds}, got {s['kind']!r}")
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
    jump = s.get("jump_aware")
    if jump is not None:
        if s["kind"] != "mmtla":
            raise ScenarioError(f"{src}: {where}.jump_aware: only for kind 'mmtla'")
        if not isinstance(jump, dict):
            raise ScenarioError(f"{src}: {where}.jump_aware: expected a mapping, "
                                f"got {type(jump).__name__}")
        try:
            JumpSettings.from_mapping(jump)
        except ValueError as exc:
            raise ScenarioError(f"{src}: {where}.{exc}") from None
    off = None
    if s.get("offset_free") is not None:
        from .core.offset_free import OffsetFreeError, OffsetFreeSettings

        try:
            off = OffsetFreeSettings.from_mapping(s["offset_free"], spec.outputs,
                                                  spec.disturbance_states)
        except OffsetFreeError as exc:
            raise ScenarioError(f"{src}: {where}.offset_free: {exc}") from None
    rec = None
    if s.get("recovery_window") is not None:
        from .core.recovery_window import RecoveryWindow

        try:
            rec = RecoveryWindow.from_mapping(s["recovery_window"])
        except (ValueError, TypeError) as exc:
            raise ScenarioError(f"{src}: {where}.{exc}") from None
        if jump is None and not rec.at_start:
            raise ScenarioError(f"{src}: {where}.recovery_window: needs jump_aware (the "
                                f"window opens at a detected jump) or at_start: true "
                                f"(a window at the start-up only)")
    return SchemeSpec(str(s["name"]), s["kind"], str(s.get("label", s["name"])), m,
                      s.get("weights", {}) or {}, s.get("switching", {}) or {}, proj,
                      None if jump is None else dict(jump), off, rec)


def _thesis(d: dict[str, Any], names: list[str], outputs: tuple[str, ...],
            src: str) -> dict[str, Any]:
    thesis = d.get("thesis", {}) or {}
    if not isinstance(thesis, dict) or set(thesis) - set(names):
        raise ScenarioError(f"{src}: thesis: expected a mapping from scheme names {names}")
    if len(outputs) > 1:
        for name, per in thesis.items():
            if not isinstance(per, dict) or set(per) - set(outputs):
                raise ScenarioError(f"{src}: thesis.{name}: expected a scheme name mapping to "
                                    f"figures per output {outputs}")
    return thesis


def _parse(raw: Any, src: str) -> Scenario:
    spec = _plant_of(raw, src)
    sch = spec.schema
    d = _keys(raw, (_TOP_REQUIRED | sch.top[0], _TOP_OPTIONAL | sch.top[1]), "top level", src)
    pl = _keys(d["plant"], sch.plant, "plant", src)
    options = pl.get("options", {}) or {}
    if not isinstance(options, dict):
        raise ScenarioError(f"{src}: plant.options: expected a mapping")
    extra: dict[str, Any] = {}
    box = _keys(d["box"], _BOX_KEYS, "box", src)
    if spec.loop == "siso":
        model = spec.model(options)
        n, p = model.n, model.p
        extra["x0"] = _floats(pl.get("x0", [0.0] * n), "plant.x0", src, n).reshape(-1)
        extra["theta0"], extra["theta_changes"] = _true_theta(d, p, src)
        lower = _floats(box["lower"], "box.lower", src, p).reshape(-1)
    else:
        extra.update(_rig(pl, spec, src))
        lower = _floats(box["lower"], "box.lower", src).reshape(-1)
    upper = _floats(box["upper"], "box.upper", src, lower.size).reshape(-1)
    if np.any(lower > upper):
        i = int(np.nonzero(lower > upper)[0][0])
        raise ScenarioError(f"{src}: box: lower[{i}] = {lower[i]} > upper[{i}] = {upper[i]}")
    if "theta0" in extra:
        for label, val in [("theta.initial", extra["theta0"])] + [
                (f"theta.changes[{i}].value", v) for i, (_, v) in
                enumerate(extra["theta_changes"])]:
            if np.any(val < lower) or np.any(val > upper):
                raise ScenarioError(f"{src}: {label}: true parameter {val.tolist()} is "
                                    "outside the box")
    refs = _references(d["reference"], spec.outputs, src)
    horizon = _positive(d["horizon"], "horizon", src)
    tc = _positive(d["control_period"], "control_period", src)
    if "substeps" in sch.top[1]:
        substeps = d.get("substeps", 1)
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ScenarioError(f"{src}: substeps: expected an integer >= 1, got {substeps!r}")
        extra["substeps"] = substeps
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{src}: seed: expected an integer >= 0, got {seed!r}")
    if "noise_std" in sch.top[1]:
        noise = d.get("noise_std", 0.0)
        if isinstance(noise, bool) or not isinstance(noise, (int, float)) or noise < 0:
            raise ScenarioError(f"{src}: noise_std: expected a number >= 0, got {noise!r}")
        extra["noise_std"] = float(noise)
    if "control_mode" in sch.top[1]:
        mode = d.get("control_mode", "zoh")
        if mode not in ("zoh", "continuous"):
            raise ScenarioError(f"{src}: control_mode: expected 'zoh' or 'continuous', "
                                f"got {mode!r}")
        extra["control_mode"] = mode
    met = _keys(d.get("metrics", {}) or {}, _METRIC_KEYS, "metrics", src)
    # the single-input tables sample at 100 Hz, the rigs' at their control rate
    rate = _positive(met.get("rate_hz", 100.0 if spec.loop == "siso" else 1.0 / tc),
                     "metrics.rate_hz", src)
    band = _positive(met.get("band", 0.02), "metrics.band", src)
    ratio = 1.0 / (rate * tc)
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ScenarioError(f"{src}: metrics.rate_hz: {rate} Hz is not an integer divisor of "
                            f"the control rate {1.0 / tc:g} Hz")
    common = _keys(d["common"], sch.common, "common", src)
    ctrl = _keys(common["controller"], sch.controller, "common.controller", src)
    obs = _keys(common.get("observer", {}) or {}, sch.observer, "common.observer", src)
    if "A" in sch.observer[0]:
        _floats(obs["A"], "common.observer.A", src)
    if "gains" in ctrl:
        gains = ctrl["gains"]
        if not isinstance(gains, dict) or set(gains) != set(spec.outputs):
            raise ScenarioError(f"{src}: common.controller.gains: expected gains per output "
                                f"{spec.outputs}")
    if sch.ekf is not None:
        extra["ekf"] = _keys(d.get("ekf", {}) or {}, sch.ekf, "ekf", src)
        if extra["ekf"].get("theta", "nominal") not in ("nominal", "estimate"):
            raise ScenarioError(f"{src}: ekf.theta: expected 'nominal' or 'estimate'")
    raw_schemes = d["schemes"]
    if not isinstance(raw_schemes, list) or not raw_schemes:
        raise ScenarioError(f"{src}: schemes: expected a non-empty list")
    schemes = [_scheme(s, i, spec, src) for i, s in enumerate(raw_schemes)]
    names = [s.name for s in schemes]
    if len(set(names)) != len(names):
        raise ScenarioError(f"{src}: schemes: scheme names must be unique, got {names}")
    return Scenario(
        source=src, name=str(d["name"]), table=d.get("table"), case=d.get("case"),
        title=str(d.get("title", d["name"])), plant=spec.name, outputs=spec.outputs,
        plant_options=options, lower=lower, upper=upper, references=refs, horizon=horizon,
        control_period=tc, seed=seed, rate_hz=rate, band=band, common=common,
        controller={**sch.controller_defaults, **ctrl}, schemes=schemes,
        thesis=_thesis(d, names, spec.outputs, src), notes=str(d.get("notes", "")), **extra,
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
