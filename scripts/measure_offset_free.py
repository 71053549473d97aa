"""Measure the offset-free option against the targets of issue 14 (in process).

Runs a scheme of a shipped MIMO scenario with its controller wrapped in
:class:`mmtla_control.core.offset_free.OffsetFreeController` and prints per output
the rows' metrics (RMSE, M_p, t_s, e_ss, and the fault recovery where the scenario
has faults), beside the unwrapped scheme's figures.

    python scripts/measure_offset_free.py trms_step --fidelity lab
    python scripts/measure_offset_free.py trms_faults --fidelity thesis --ki 20 3
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from mmtla_control.core.loop import simulate_mimo
from mmtla_control.core.metrics import recovery, tracking_metrics
from mmtla_control.core.offset_free import (
    DisturbanceSettings,
    IntegralSettings,
    OffsetFreeController,
    disturbance_observer,
)
from mmtla_control.mimo_runner import build_parts
from mmtla_control.scenario import resolve_scenario
from mmtla_control.scenario_mimo import OUTPUT_STATES, load_mimo_scenario

#: Offset-free settings per plant (the ones measured in docs/control.md): disturbance
#: states in the EKF (``q_d``), no integral action (``ki`` 0) unless asked for.
DEFAULTS: dict[str, dict[str, Any]] = {
    "trms": {"q_d": 100.0, "ki": 0.0, "separation": {"pitch": 0.05, "yaw": 0.6},
             "limit": {"pitch": 0.5, "yaw": 4.0}},
    "heli": {"q_d": 100.0, "ki": 0.0, "separation": {"elevation": 0.05, "travel": 0.1},
             "limit": {"elevation": 0.5, "travel": 0.5}},
}


def run(name: str, scheme: str, fidelity: str, settings: dict[str, Any] | None,
        horizon: float | None = None) -> dict[str, Any]:
    """Metrics per output of one run; ``settings`` None runs the scheme unwrapped."""
    scn = load_mimo_scenario(resolve_scenario(name))
    if horizon is not None:
        scn.horizon = horizon
    spec = next(s for s in scn.schemes if s.name == scheme)
    parts = build_parts(scn, spec)
    ctrl: Any = parts.controller
    observer = parts.observer
    if settings is not None and settings.get("q_d") is not None:
        channels = settings.get("channels") or ((1, 3) if scn.plant == "trms" else (1, 3, 5))
        ek = scn.ekf
        observer = disturbance_observer(
            parts.model, parts.measured,
            DisturbanceSettings.from_mapping({"q": settings["q_d"]}, channels),
            ek.get("Q", 1.0 / 3.0), ek.get("R", 0.1 / 3.0), ek.get("P0", 1.0),
            ek.get("noise_time", "continuous"))
    if settings is not None:
        settings = {k: v for k, v in settings.items() if k not in ("q_d", "channels")}
        st = IntegralSettings.from_mapping(settings, scn.outputs)
        ctrl = OffsetFreeController(ctrl, st, scn.control_period,
                                    None if scn.plant == "heli" else scn.u_limit)
    if scn.plant == "heli":
        from heli_sim import make_plant
    else:
        from trms_sim import make_plant
    plant = make_plant(scn, fidelity)
    every = int(round(1.0 / (scn.rate_hz * scn.control_period)))
    res = simulate_mimo(plant, parts.scheme, ctrl, parts.reference, parts.order, scn.horizon,
                        scn.control_period, observer, scn.ekf.get("theta", "nominal"),
                        parts.nominal, every, scn.freeze_when_saturated, parts.outputs)
    out: dict[str, Any] = {"counters": {k: v for k, v in res.counters.items()
                                        if k.startswith("integral")}}
    for i, o in enumerate(scn.outputs):
        step = scn.references[o].get("type") == "step"
        m = tracking_metrics(res.t, res.y[:, i], res.yd[:, i, 0], res.u[:, i],
                             band=scn.band, step=step)
        row = {k: m[k] for k in ("rmse", "mp", "ts", "ess")}
        ev = scn.events()
        if ev:
            y = res.x[:, OUTPUT_STATES[scn.plant][i]]
            yd = res.yd[:, i, 0]
            rec = recovery(res.t, y - yd, ev, scn.band * float(np.max(np.abs(yd))))
            row["recovery_s"] = [r["recovery_s"] for r in rec]
        out[o] = row
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--fidelity", default="lab", choices=("thesis", "lab"))
    ap.add_argument("--scheme", default="mmtla")
    ap.add_argument("--ki", type=float, nargs="*", help="integral gains per output")
    ap.add_argument("--separation", type=float, nargs="*")
    ap.add_argument("--limit", type=float, nargs="*")
    ap.add_argument("--horizon", type=float)
    ap.add_argument("--qd", type=float, help="EKF disturbance-state intensity (0: none)")
    ap.add_argument("--channels", type=int, nargs="*",
                    help="states the disturbances enter (TRMS default: 1 3)")
    ap.add_argument("--baseline", action="store_true", help="also run the unwrapped scheme")
    args = ap.parse_args(argv)
    plant = "heli" if args.scenario.startswith("heli") else "trms"
    st = dict(DEFAULTS[plant])
    for k in ("ki", "separation", "limit"):
        if getattr(args, k):
            st[k] = getattr(args, k)
    if args.qd is not None:
        st["q_d"] = args.qd or None
    if args.channels:
        st["channels"] = tuple(args.channels)
    print("settings", json.dumps(st))
    new = run(args.scenario, args.scheme, args.fidelity, st, args.horizon)
    print("offset-free", json.dumps(new))
    if args.baseline:
        print("baseline   ", json.dumps(run(args.scenario, args.scheme, args.fidelity, None,
                                            args.horizon)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
