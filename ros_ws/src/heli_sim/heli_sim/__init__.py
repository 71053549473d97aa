"""3-DOF laboratory helicopter simulator (thesis ch. 6): physics and fidelity levels.

``model`` holds the physics (Table 6.1 with the corrections of the plant notes)
at two fidelity levels; :func:`make_plant` builds the simulated rig of a MIMO
scenario.
"""

from typing import Any

from mmtla_control.simulators.faults import with_encoder_faults

from .model import FIDELITIES, HeliParams, HeliPlant, heli_rhs

__all__ = ["FIDELITIES", "HeliParams", "HeliPlant", "heli_rhs", "make_plant"]


def make_plant(scn, fidelity: str) -> Any:
    """The simulated rig of a MIMO scenario; ``plant.options`` as for the TRMS, plus
    ``v_max``, ``motor_tau``, ``elevation_limits``; other keys scale a constant."""
    opts = dict(scn.plant_options)
    kw = {k: opts.pop(k) for k in ("v_max", "motor_tau", "noise_std", "substeps") if k in opts}
    for k in ("elevation_limits", "pitch_limits", "counts_per_rev"):
        if k in opts:
            kw[k] = tuple(opts.pop(k))
    params = HeliParams().scaled({k: float(v) for k, v in opts.items()})
    plant = HeliPlant(params=params, fidelity=fidelity, changes=scn.changes, seed=scn.seed, **kw)
    return with_encoder_faults(plant, scn.encoder_faults)
