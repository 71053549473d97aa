"""The campaign's one door to the project's scenario loader and runner.

A campaign builds every run's scenario as a YAML mapping (a shipped base with the
drawn settings applied); :func:`run_scheme` validates that mapping with the
project's loader (``scenario``) and runs one of its schemes with the project's
runner (``runner.run_scheme``), returning the ``mmtla-sim`` rows. Nothing else in
:mod:`mmtla_control.campaign` imports the loader or the runner; the plants' facts
come from the registry (``registry.PLANTS``), and the simulators only through it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SchemeOutcome", "is_rig", "plant_constants", "run_scheme"]

FloatArray = NDArray[np.float64]

#: Constants a campaign never draws by default (physics, not the rig).
_FIXED_CONSTANTS = {"g"}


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


def is_rig(plant: Any) -> bool:
    """Whether ``plant`` (a ``plant.model`` name) is a registered rig: a simulator of
    physical constants and fidelity levels, not of theta (the ``mimo`` loop)."""
    from ..registry import PLANTS

    return plant in PLANTS and PLANTS[plant].loop == "mimo"


def plant_constants(raw: dict[str, Any], src: str) -> tuple[str, ...]:
    """Names of the physical constants of a rig's simulator (what a draw may scale),
    read from the simulated plant of the scenario mapping ``raw``."""
    from ..scenario import _parse

    scn = _parse(raw, src)
    plant = scn.spec.make_plant(scn, None)
    params = getattr(plant, "params", None)
    if params is None or not dataclasses.is_dataclass(params):
        raise ValueError(f"plant {scn.plant!r}: its simulator has no physical constants")
    return tuple(f.name for f in dataclasses.fields(params)
                 if isinstance(getattr(params, f.name), float) and f.name not in _FIXED_CONSTANTS)


def run_scheme(raw: dict[str, Any], scheme: str, fidelity: str | None, src: str,
               dry: bool = False) -> SchemeOutcome:
    """Validate the scenario mapping ``raw`` and run its scheme ``scheme``.

    Parameters
    ----------
    raw : dict
        A scenario in the schema of ``scenario`` (any registered plant).
    scheme : str
        Name of the scheme to run.
    fidelity : str or None
        Fidelity level of a rig's simulator (``None``: the scenario's).
    src : str
        Name used in error messages for this mapping.
    dry : bool
        Validate and build the scheme (models, controller, observer) only: no run, no rows.

    Raises
    ------
    ScenarioError
        The mapping does not validate (the loader's message names the key).
    """
    from ..runner import build_parts, rows_for
    from ..runner import run_scheme as run
    from ..scenario import _parse

    scn = _parse(raw, src)
    spec = next(s for s in scn.schemes if s.name == scheme)
    rig = scn.spec.loop == "mimo"
    fid = (fidelity or scn.fidelity) if rig else None
    theta = np.asarray(scn.spec.make_plant(scn, fid).theta, dtype=float) if rig else scn.theta0
    if dry:
        parts = build_parts(scn, spec)
        return SchemeOutcome([], parts.scheme.bank.theta0, theta, scn.lower, scn.upper, 0.0)
    r = run(scn, spec, fid)
    return SchemeOutcome(rows_for(scn, [r]), r.models0, theta, scn.lower, scn.upper,
                         r.result.wall_time)
