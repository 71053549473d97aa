"""Drawing a campaign's runs: each run's scenario mapping from the spec and the run index.

Run ``i`` draws from ``SeedSequence(spec.seed, spawn_key=(i, 0))`` (numpy's
``spawn`` child ``i``) and gets its noise seed from the child ``(i, 1)``: a run's
scenario depends on the spec and ``i`` only, never on which worker runs it or in
which order, so the same spec gives the same rows on any number of workers.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import CampaignError
from .spec import CampaignSpec, Cell

__all__ = ["Draw", "check_draws", "draw_run", "grid_counts", "run_seeds"]


@dataclass
class Draw:
    """One run's scenario: the base with the drawn settings applied."""

    run: int
    seed: int
    cell: Cell
    raw: dict[str, Any]
    settings: dict[str, Any]
    schemes: list[str]
    compare: str


def run_seeds(spec_seed: int, run: int) -> tuple[np.random.SeedSequence, int]:
    """The draw stream of run ``run`` and its scenario (noise) seed, in [0, 2^32)."""
    draws = np.random.SeedSequence(spec_seed, spawn_key=(run, 0))
    noise = np.random.SeedSequence(spec_seed, spawn_key=(run, 1))
    return draws, int(noise.generate_state(1, dtype=np.uint32)[0])


def grid_counts(n: int, p: int) -> list[int]:
    """Points per axis of a p-dimensional grid of exactly ``n`` points, as even as n allows.

    The prime factors of ``n``, largest first, each multiply the axis with the fewest
    points so far (``grid_counts(8, 2) == [4, 2]``, ``grid_counts(7, 2) == [7, 1]``).
    """
    factors, m, f = [], n, 2
    while m > 1:
        while m % f == 0:
            factors.append(f)
            m //= f
        f += 1
    counts = [1] * p
    for f in sorted(factors, reverse=True):
        i = int(np.argmin(counts))
        counts[i] *= f
    return counts


def _theta_value(rule: dict[str, Any], rng: np.random.Generator, nominal: np.ndarray,
                 lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    if rule["draw"] == "box":
        return lo + rng.random(lo.size) * (hi - lo)
    pm = rule["pm_percent"] / 100.0
    return np.clip(nominal * (1.0 + pm * rng.uniform(-1.0, 1.0, nominal.size)), lo, hi)


def _factors(rule: dict[str, Any], rng: np.random.Generator) -> dict[str, float]:
    pm = rule["pm_percent"] / 100.0
    u = rng.uniform(-1.0, 1.0, len(rule["constants"]))
    return {c: float(1.0 + pm * v) for c, v in zip(rule["constants"], u)}


def draw_run(spec: CampaignSpec, run: int) -> Draw:
    """The scenario mapping and the drawn settings of run ``run`` (0 <= run < spec.total)."""
    if not 0 <= run < spec.total:
        raise IndexError(f"run {run} outside 0..{spec.total - 1}")
    cell = spec.cell_of(run)
    base = spec.bases[cell.base]
    stream, seed = run_seeds(spec.seed, run)
    rng = np.random.default_rng(stream)
    raw = copy.deepcopy(base.raw)
    raw.pop("thesis", None)
    raw["schemes"] = [s for s in raw["schemes"] if str(s.get("name")) in base.schemes]
    raw["seed"] = seed
    if spec.horizon is not None:
        raw["horizon"] = spec.horizon
    settings: dict[str, Any] = {}
    lo = np.asarray(raw["box"]["lower"], dtype=float)
    hi = np.asarray(raw["box"]["upper"], dtype=float)
    if cell.fidelity is not None:
        raw["plant"]["fidelity"] = cell.fidelity
    if cell.noise_std is not None:
        raw["noise_std"] = cell.noise_std
        settings["noise_std"] = cell.noise_std
    if base.mimo:
        opts = dict(raw["plant"].get("options") or {})
        if spec.theta is not None:
            f = _factors(spec.theta, rng)
            for c, v in f.items():
                opts[c] = float(opts.get(c, 1.0)) * v
            settings["constants"] = f
        raw["plant"]["options"] = opts
        if spec.jumps is not None:
            c0, c1 = spec.jumps["count"]
            k = int(rng.integers(c0, c1 + 1))
            ts = np.sort(rng.uniform(*spec.jumps["t"], size=k))
            raw["plant"]["changes"] = [{"t": float(t), "scale": _factors(spec.jumps["value"], rng)}
                                       for t in ts]
            settings["jumps"] = raw["plant"]["changes"]
    else:
        nominal = np.asarray(raw["theta"]["initial"], dtype=float)
        if spec.theta is not None:
            th = _theta_value(spec.theta, rng, nominal, lo, hi)
            raw["theta"]["initial"] = th.tolist()
            settings["theta"] = th.tolist()
        if spec.jumps is not None:
            c0, c1 = spec.jumps["count"]
            k = int(rng.integers(c0, c1 + 1))
            ts = np.sort(rng.uniform(*spec.jumps["t"], size=k))
            ch = [{"t": float(t), "value": _theta_value(spec.jumps["value"], rng, nominal, lo,
                                                        hi).tolist()} for t in ts]
            raw["theta"]["changes"] = ch
            settings["jumps"] = ch
    if cell.placement_type is not None:
        targets = spec.placement["schemes"] if spec.placement and spec.placement["schemes"] \
            else [s["name"] for s in raw["schemes"] if s.get("kind") == "mmtla"]
        t, n = cell.placement_type, cell.placement_n
        models: dict[str, Any] = {"type": t}
        if t == "list":
            models["values"] = (lo + rng.random((int(n or 1), lo.size)) * (hi - lo)).tolist()
        elif t == "grid":
            models["counts"] = grid_counts(int(n or 1), lo.size)
        elif t == "qmc":
            models.update(n=int(n or 1), seed=seed)
        for s in raw["schemes"]:
            if s["name"] in targets:
                s["models"] = models
                if s.get("weights"):
                    s["weights"] = {k: v for k, v in s["weights"].items() if k != "w0"}
        settings["placement"] = {"type": t, "n": n, "schemes": list(targets)}
    if cell.fidelity is not None:
        settings["fidelity"] = cell.fidelity
    return Draw(run, seed, cell, raw, settings, list(base.schemes), base.compare)


def scheme_mapping(draw: Draw, scheme: str) -> dict[str, Any]:
    """The run's scenario with only ``scheme`` (what :func:`adapter.run_scheme` takes)."""
    return {**draw.raw, "schemes": [s for s in draw.raw["schemes"] if s["name"] == scheme]}


def check_draws(spec: CampaignSpec) -> None:
    """Draw the first run of every cell and validate it with the loader (no run).

    Raises :class:`CampaignError` naming the spec, the cell and the loader's key, so
    a bad spec fails before any run starts.
    """
    from ..scenario import ScenarioError
    from .adapter import run_scheme

    for c, cell in enumerate(spec.cells):
        d = draw_run(spec, c * spec.runs)
        for s in d.schemes:
            src = f"{spec.source} [base {cell.base}, scheme {s}]"
            try:
                run_scheme(scheme_mapping(d, s), s, cell.fidelity, src, dry=True)
            except ScenarioError as exc:
                raise CampaignError(f"{spec.source}: the drawn scenario does not validate: "
                                    f"{exc}") from None
            except ValueError as exc:
                raise CampaignError(f"{src}: {exc}") from None
