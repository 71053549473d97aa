"""Twin Rotor MIMO System simulator (thesis ch. 5): physics and fidelity levels.

``model`` holds the physics (Table 5.1, eq. A.6) at two fidelity levels;
:func:`make_plant` builds the simulated rig of a MIMO scenario. Scenario
``plant.options``: ``cross_sign``, ``u_max``, ``counts_per_rev``, ``noise_std``,
``pitch_limits``, ``substeps``; any other key names a physical constant of
:class:`TRMSParams` and scales it.
"""

from typing import Any

from mmtla_control.simulators.faults import with_encoder_faults

from .model import FIDELITIES, TRMSParams, TRMSPlant, trms_rhs

__all__ = ["FIDELITIES", "TRMSParams", "TRMSPlant", "make_plant", "trms_rhs"]


def make_plant(scn, fidelity: str) -> Any:
    """The simulated rig of a MIMO scenario (``mmtla_control.scenario``)."""
    opts = dict(scn.plant_options)
    cross = opts.pop("cross_sign", "thesis")
    kw = {k: opts.pop(k) for k in ("u_max", "counts_per_rev", "noise_std", "substeps")
          if k in opts}
    if "pitch_limits" in opts:
        kw["pitch_limits"] = tuple(opts.pop("pitch_limits"))
    params = TRMSParams(cross_sign=cross).scaled({k: float(v) for k, v in opts.items()})
    plant = TRMSPlant(params=params, fidelity=fidelity, changes=scn.changes, seed=scn.seed, **kw)
    return with_encoder_faults(plant, scn.encoder_faults)
