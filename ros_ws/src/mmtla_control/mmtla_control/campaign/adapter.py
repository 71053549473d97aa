"""The campaign's one door to the project's scenario loader and runner.

A campaign builds every run's scenario as a YAML mapping (a shipped base with the
drawn settings applied); :func:`run_scheme` validates that mapping with the
project's loader and runs one of its schemes with the project's runner, returning
the ``mmtla-sim`` rows. Nothing else in :mod:`mmtla_control.campaign` imports the
loader, the runner or a simulator, so a change of their API is a change here only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SchemeOutcome", "is_rig", "plant_constants", "run_scheme"]

FloatArray = NDArray[np.float64]

#: The MIMO plants (their simulators take physical constants, not theta).
MIMO_PLANTS = ("trms", "heli")
#: Constants a campaign never draws by default (physics, not the rig).
_FIXED_CONSTANTS = {"heli": {"g"}}


@dataclass
class SchemeOutcome:
    """What one scheme of one run gave: its rows and the facts the campaign scores.

    ``rows`` are the ``mmtla-sim`` rows (one per output), ``models0`` the scheme's
    initial models (N, p), ``theta_true`` the plant's true parameter at t = 0 (p,),
    ``lower``/``upper`` the scenario's box.
    """

    rows: list[dict[str, Any]]
    models0: FloatArray
    theta_true: FloatArray
    lower: FloatArray
    upper: FloatArray
    wall_time_s: float


def is_rig(plant: object) -> bool:
    """Whether ``plant`` (a ``plant.model`` name) is a rig: a simulator of physical
    constants and fidelity levels, not of theta."""
    return plant in MIMO_PLANTS


def plant_constants(raw: dict[str, Any], src: str) -> tuple[str, ...]:
    """Names of the physical constants of a rig's simulator (what a draw may scale), for
    the scenario mapping ``raw``."""
    plant = raw["plant"]["model"]
    if plant == "trms":
        from trms_sim import TRMSParams as params
    elif plant == "heli":
        from heli_sim import HeliParams as params
    else:
        raise ValueError(f"plant {plant!r} has no physical constants (a single-input plant)")
    skip = _FIXED_CONSTANTS.get(plant, set())
    return tuple(f.name for f in dataclasses.fields(params)
                 if f.type in ("float", float) and f.name not in skip)


def run_scheme(raw: dict[str, Any], scheme: str, fidelity: str | None, src: str,
               dry: bool = False) -> SchemeOutcome:
    """Validate the scenario mapping ``raw`` and run its scheme ``scheme``.

    Parameters
    ----------
    raw : dict
        A scenario in the schema of ``scenario`` (single-input) or ``scenario_mimo``.
    scheme : str
        Name of the scheme to run.
    fidelity : str or None
        Fidelity level of a MIMO plant's simulator (``None``: the scenario's).
    src : str
        Name used in error messages for this mapping.
    dry : bool
        Validate and build the scheme's models only (no run, no rows).

    Raises
    ------
    ScenarioError
        The mapping does not validate (the loader's message names the key).
    """
    plant = (raw.get("plant") or {}).get("model") if isinstance(raw, dict) else None
    if is_rig(plant):
        from ..mimo_runner import build_parts, mimo_rows, run_mimo
        from ..scenario_mimo import _parse as parse_mimo

        mscn = parse_mimo(raw, src)
        spec = next(s for s in mscn.schemes if s.name == scheme)
        if plant == "heli":
            from heli_sim import make_plant
        else:
            from trms_sim import make_plant
        fid = fidelity or mscn.fidelity
        theta = np.asarray(make_plant(mscn, fid).theta, dtype=float)
        if dry:
            parts = build_parts(mscn, spec)
            return SchemeOutcome([], parts.scheme.bank.theta0, theta, mscn.lower, mscn.upper, 0.0)
        run = run_mimo(mscn, spec, make_plant, fid)
        return SchemeOutcome(mimo_rows(mscn, [run]), run.result.theta_bank[0], theta,
                             mscn.lower, mscn.upper, run.result.wall_time)
    from ..plants.siso import MODELS
    from ..runner import _run_one, build_controller, build_scheme, rows_for
    from ..scenario import _parse as parse_siso

    scn = parse_siso(raw, src)
    spec = next(s for s in scn.schemes if s.name == scheme)
    if dry:
        model = MODELS[scn.plant](**scn.plant_options)
        build_controller(scn, model)
        bank = build_scheme(scn, spec, model).bank
        return SchemeOutcome([], bank.theta0, scn.theta0, scn.lower, scn.upper, 0.0)
    srun = _run_one(scn, spec)
    return SchemeOutcome(rows_for(scn, [srun]), srun.models0, scn.theta0, scn.lower, scn.upper,
                         srun.result.wall_time)
