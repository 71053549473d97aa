"""Campaign specs: load and validate the YAML that names a base scenario and what to draw.

A spec (``campaigns/*.yaml``)::

    name: siso_jumps
    title: "Cases 3.1 and 3.2 with drawn jump times and values"
    seed: 316                      # the campaign's seed; run i's seeds derive from (seed, i)
    runs: 20                       # runs per cell of the sweep
    batch_size: 4                  # runs per Dask task
    base: [case_3_1, case_3_2]     # shipped scenario names or paths (relative to the spec)
    horizon: 12.0                  # optional: every run's horizon [s]
    schemes: [mmtla, cezayirli]    # the base's schemes to compare (default: all)
    compare: mmtla                 # the MMTLA scheme (default: the first of kind mmtla)
    theta: {draw: box}             # true theta at t = 0: uniform in the box, or
                                   # {draw: nominal, pm_percent: 10[, constants: [...]]}
    jumps: {count: [1, 2], t: [2.0, 10.0], value: {draw: box}}
    placement: {n: [2, 4, 8], type: [list, grid, qmc, simplex], schemes: [mmtla]}
    fidelity: [thesis, lab]        # MIMO plants only (a sweep dimension)
    noise_std: [0.0, 0.01]         # single-input plants only (a sweep dimension)

The sweep's cells are the product of ``base``, ``fidelity``, ``noise_std`` and the
placement (``type`` x ``n``; ``simplex`` and ``vertices`` fix N and make one cell);
each cell gets ``runs`` drawn runs. For the single-input plants theta is drawn
directly (inside the box: a value drawn around the nominal is clipped to it); the
MIMO simulators take physical constants, so ``draw: nominal`` scales each named
constant by a factor uniform in ``1 +- pm_percent / 100`` (default: all of them)
and the true theta is the simulator's. Unknown keys are rejected; every error names
the spec file and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import CampaignError

__all__ = ["CampaignSpec", "Cell", "load_spec", "parse_spec", "shipped_specs"]

_TOP_REQUIRED = {"name", "seed", "runs", "base"}
_TOP_OPTIONAL = {"title", "batch_size", "horizon", "schemes", "compare", "theta", "jumps",
                 "placement", "fidelity", "noise_std", "notes"}
_THETA_KEYS = {"draw", "pm_percent", "constants"}
_JUMP_KEYS = {"count", "t", "value"}
_PLACEMENT_KEYS = {"n", "type", "schemes"}
PLACEMENT_TYPES = ("list", "grid", "qmc", "simplex", "vertices")
FIDELITIES = ("thesis", "lab")


@dataclass(frozen=True)
class Cell:
    """One cell of the sweep: which base and which fixed settings its runs share."""

    base: str
    fidelity: str | None
    noise_std: float | None
    placement_type: str | None
    placement_n: int | None


@dataclass
class Base:
    """A base scenario: its name, mapping, plant and the facts a draw needs."""

    name: str
    raw: dict[str, Any]
    plant: str
    mimo: bool
    schemes: list[str]
    compare: str


@dataclass
class CampaignSpec:
    """A validated campaign spec (see the module docstring)."""

    source: str
    name: str
    title: str
    seed: int
    runs: int
    batch_size: int
    bases: dict[str, Base]
    horizon: float | None
    theta: dict[str, Any] | None
    jumps: dict[str, Any] | None
    placement: dict[str, Any] | None
    cells: list[Cell]
    digest: str
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """Number of runs of the campaign."""
        return self.runs * len(self.cells)

    def cell_of(self, run: int) -> Cell:
        return self.cells[run // self.runs]


def _err(src: str, key: str, msg: str) -> CampaignError:
    return CampaignError(f"{src}: {key}: {msg}")


def _int(v: Any, src: str, key: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise _err(src, key, f"expected an integer >= {lo}, got {v!r}")
    return v


def _num(v: Any, src: str, key: str, lo: float | None = None, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v:
        raise _err(src, key, f"expected a number, got {v!r}")
    if lo is not None and (v <= lo if strict else v < lo):
        raise _err(src, key, f"expected a number {'>' if strict else '>='} {lo}, got {v!r}")
    return float(v)


def _list(v: Any) -> list[Any]:
    return list(v) if isinstance(v, (list, tuple)) else [v]


def _mapping(v: Any, src: str, key: str, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise _err(src, key, f"expected a mapping, got {type(v).__name__}")
    bad = sorted(set(v) - allowed)
    if bad:
        raise _err(src, f"{key}.{bad[0]}", f"unknown key; expected one of {sorted(allowed)}")
    return v


def _interval(v: Any, src: str, key: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise _err(src, key, f"expected [low, high], got {v!r}")
    lo, hi = (_num(x, src, key) for x in v)
    if lo > hi:
        raise _err(src, key, f"low {lo} > high {hi}")
    return lo, hi


def _draw_rule(v: Any, src: str, key: str, mimo: bool, constants: tuple[str, ...]
               ) -> dict[str, Any]:
    d = _mapping(v, src, key, _THETA_KEYS)
    draw = d.get("draw")
    if draw not in ("box", "nominal"):
        raise _err(src, f"{key}.draw", f"expected 'box' or 'nominal', got {draw!r}")
    if draw == "box":
        if mimo:
            raise _err(src, f"{key}.draw", "'box' draws theta itself, which only the "
                       "single-input plants take; the MIMO simulators take physical constants "
                       "(use draw: nominal with pm_percent)")
        if "pm_percent" in d or "constants" in d:
            raise _err(src, key, "pm_percent and constants are for draw: nominal")
        return {"draw": "box"}
    if "pm_percent" not in d:
        raise _err(src, f"{key}.pm_percent", "missing (draw: nominal needs +-p %)")
    pm = _num(d["pm_percent"], src, f"{key}.pm_percent", 0.0)
    if pm >= 100.0:
        raise _err(src, f"{key}.pm_percent", f"expected < 100, got {pm}")
    out: dict[str, Any] = {"draw": "nominal", "pm_percent": pm}
    if "constants" in d:
        if not mimo:
            raise _err(src, f"{key}.constants", "only for the MIMO plants (physical constants)")
        names = _list(d["constants"])
        bad = [c for c in names if c not in constants]
        if bad or not names:
            raise _err(src, f"{key}.constants", f"unknown constant {bad[0] if bad else None!r}; "
                       f"expected some of {list(constants)}")
        out["constants"] = [str(c) for c in names]
    elif mimo:
        out["constants"] = list(constants)
    return out


def _resolve_base(name: Any, src: str, here: Path) -> tuple[str, dict[str, Any]]:
    from ..scenario import ScenarioError, resolve_scenario

    if not isinstance(name, str) or not name:
        raise _err(src, "base", f"expected a scenario name or path, got {name!r}")
    local = here / name
    try:
        path = local if local.is_file() else resolve_scenario(name)
    except ScenarioError as exc:
        raise _err(src, "base", str(exc)) from None
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise _err(src, "base", f"{path}: cannot read: {exc}") from None
    if not isinstance(raw, dict):
        raise _err(src, "base", f"{path}: expected a scenario mapping")
    return Path(name).stem if local.is_file() else name, raw


def parse_spec(raw: Any, src: str, here: Path | None = None) -> CampaignSpec:
    """Validate a spec mapping (``here``: directory that relative base paths start from)."""
    from .adapter import is_rig, plant_constants

    here = here or Path.cwd()
    if not isinstance(raw, dict):
        raise _err(src, "top level", f"expected a mapping, got {type(raw).__name__}")
    bad = sorted(set(raw) - _TOP_REQUIRED - _TOP_OPTIONAL)
    if bad:
        raise _err(src, bad[0], f"unknown key; expected one of "
                   f"{sorted(_TOP_REQUIRED | _TOP_OPTIONAL)}")
    missing = sorted(_TOP_REQUIRED - set(raw))
    if missing:
        raise _err(src, missing[0], "missing required key")
    name = str(raw["name"])
    seed = _int(raw["seed"], src, "seed", 0)
    runs = _int(raw["runs"], src, "runs", 1)
    batch = _int(raw.get("batch_size", 4), src, "batch_size", 1)
    horizon = None if raw.get("horizon") is None else _num(raw["horizon"], src, "horizon", 0.0,
                                                            strict=True)
    bases: dict[str, Base] = {}
    for b in _list(raw["base"]):
        bname, braw = _resolve_base(b, src, here)
        if bname in bases:
            raise _err(src, "base", f"{bname!r} named twice")
        plant = (braw.get("plant") or {}).get("model") if isinstance(braw.get("plant"),
                                                                    dict) else None
        mimo = is_rig(plant)
        all_schemes = [str(s.get("name")) for s in braw.get("schemes") or []
                       if isinstance(s, dict)]
        kinds = {str(s.get("name")): s.get("kind") for s in braw.get("schemes") or []
                 if isinstance(s, dict)}
        schemes = [str(s) for s in _list(raw["schemes"])] if "schemes" in raw else all_schemes
        for s in schemes:
            if s not in all_schemes:
                raise _err(src, "schemes", f"base {bname!r} has no scheme {s!r} "
                           f"(it has {all_schemes})")
        if "compare" in raw:
            compare = str(raw["compare"])
            if compare not in schemes:
                raise _err(src, "compare", f"{compare!r} is not one of the schemes {schemes}")
        else:
            mm = [s for s in schemes if kinds.get(s) == "mmtla"]
            if not mm:
                raise _err(src, "compare", f"base {bname!r}: no scheme of kind mmtla among "
                           f"{schemes}; name the compared scheme")
            compare = mm[0]
        if len(schemes) < 2:
            raise _err(src, "schemes", f"expected at least two schemes to compare, got {schemes}")
        bases[bname] = Base(bname, braw, str(plant), mimo, schemes, compare)
    mimo_any = any(b.mimo for b in bases.values())
    siso_any = any(not b.mimo for b in bases.values())
    plants = {b.plant for b in bases.values() if b.mimo}
    if len(plants) > 1 and ("theta" in raw or "jumps" in raw):
        raise _err(src, "base", "theta/jumps of different MIMO plants need separate specs")
    constants = plant_constants(next(b.raw for b in bases.values() if b.mimo), src) \
        if plants else ()
    if mimo_any and siso_any and ("theta" in raw or "jumps" in raw):
        raise _err(src, "base", "theta/jumps draws mix single-input and MIMO plants; "
                   "use one spec for each")
    theta = None if raw.get("theta") is None else _draw_rule(raw["theta"], src, "theta",
                                                             mimo_any, constants)
    jumps = None
    if raw.get("jumps") is not None:
        j = _mapping(raw["jumps"], src, "jumps", _JUMP_KEYS)
        for k in ("count", "t", "value"):
            if k not in j:
                raise _err(src, f"jumps.{k}", "missing required key")
        cnt = j["count"]
        if isinstance(cnt, (list, tuple)):
            if len(cnt) != 2:
                raise _err(src, "jumps.count", f"expected an integer or [min, max], got {cnt!r}")
            c0, c1 = (_int(c, src, "jumps.count", 0) for c in cnt)
            if c0 > c1:
                raise _err(src, "jumps.count", f"min {c0} > max {c1}")
        else:
            c0 = c1 = _int(cnt, src, "jumps.count", 0)
        t0, t1 = _interval(j["t"], src, "jumps.t")
        if t0 <= 0.0:
            raise _err(src, "jumps.t", f"jump times must be > 0, got low {t0}")
        jumps = {"count": [c0, c1], "t": [t0, t1],
                 "value": _draw_rule(j["value"], src, "jumps.value", mimo_any, constants)}
    placement = None
    ptypes: list[str | None] = [None]
    pns: list[int | None] = [None]
    if raw.get("placement") is not None:
        pl = _mapping(raw["placement"], src, "placement", _PLACEMENT_KEYS)
        if "type" not in pl:
            raise _err(src, "placement.type", "missing required key")
        ptypes = [str(t) for t in _list(pl["type"])]
        for t in ptypes:
            if t not in PLACEMENT_TYPES:
                raise _err(src, "placement.type", f"expected some of {list(PLACEMENT_TYPES)}, "
                           f"got {t!r}")
        if any(t in ("list", "grid", "qmc") for t in ptypes):
            if "n" not in pl:
                raise _err(src, "placement.n", "missing (list, grid and qmc need N)")
            pns = [_int(n, src, "placement.n", 1) for n in _list(pl["n"])]
        targets = [str(s) for s in _list(pl.get("schemes", []))]
        for b in bases.values():
            for s in targets:
                if s not in b.schemes:
                    raise _err(src, "placement.schemes", f"{s!r} is not one of the schemes "
                               f"{b.schemes} of base {b.name!r}")
        placement = {"type": ptypes, "n": pns, "schemes": targets}
    fids: list[str | None] = [None]
    if raw.get("fidelity") is not None:
        if siso_any:
            raise _err(src, "fidelity", "only for the MIMO plants (trms, heli)")
        fids = [str(f) for f in _list(raw["fidelity"])]
        for f in fids:
            if f not in FIDELITIES:
                raise _err(src, "fidelity", f"expected some of {list(FIDELITIES)}, got {f!r}")
    noises: list[float | None] = [None]
    if raw.get("noise_std") is not None:
        if mimo_any:
            raise _err(src, "noise_std", "only for the single-input plants (the MIMO "
                       "simulators' noise is their lab fidelity)")
        noises = [_num(v, src, "noise_std", 0.0) for v in _list(raw["noise_std"])]
    cells = []
    for b, f, nz, pt in itertools.product(bases, fids, noises, ptypes):
        for pn in (pns if pt in ("list", "grid", "qmc") else [None]):
            cells.append(Cell(b, f, nz, pt, pn))
    canon = json.dumps({"spec": raw, "bases": {k: b.raw for k, b in bases.items()}},
                       sort_keys=True, default=str)
    digest = hashlib.sha256(canon.encode()).hexdigest()[:16]
    spec = CampaignSpec(src, name, str(raw.get("title", name)), seed, runs, batch, bases, horizon,
                        theta, jumps, placement, cells, digest, raw)
    from .draw import check_draws

    check_draws(spec)
    return spec


def load_spec(path: str | Path, runs: int | None = None) -> CampaignSpec:
    """Load and validate a spec file or a shipped spec's name; raise :class:`CampaignError`.

    ``runs`` replaces the spec's runs per cell (a smaller or larger campaign of the same
    spec; run ``i`` is drawn from ``(seed, i)`` as always, so the first cell's runs are
    those of the spec's campaign and the other cells' differ).
    """
    p = Path(path)
    if not p.is_file():
        shipped = shipped_specs()
        if str(path) in shipped:
            p = shipped[str(path)]
        else:
            raise CampaignError(f"{path}: no such file and no shipped campaign of that name "
                                f"(shipped: {sorted(shipped)})")
    try:
        raw = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise CampaignError(f"{p}: cannot read campaign spec: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise CampaignError(f"{p}: not valid YAML: {exc}") from None
    if runs is not None and isinstance(raw, dict):
        raw["runs"] = runs
    return parse_spec(raw, str(p), p.parent)


def shipped_specs() -> dict[str, Path]:
    """The campaign specs shipped with the package, by name (file stem)."""
    import importlib.resources

    root = importlib.resources.files("mmtla_control") / "campaigns"
    return {Path(str(f)).stem: Path(str(f)) for f in root.iterdir()
            if str(f).endswith(".yaml")}
