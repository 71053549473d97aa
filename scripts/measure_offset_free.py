"""Measure offset-free settings on a shipped rig scenario (in process).

Runs the scenario's ``mmtla`` scheme (or ``--scheme``) with the offset-free option
given on the command line (``core.offset_free``; the shipped ``mmtla_offset_free``
rows use ``--qd 1000`` on the TRMS, ``--ki 2 2 --separation 0.05 0.1 --limit 0.5 0.5``
on the helicopter) and prints per output RMSE, M_p, t_s, e_ss, ts_edge and the fault
recovery, as the rows of ``mmtla-sim`` give them, and for a square reference the largest
overshoot ``sgn(r) (y - r)`` of each half period (the edge that sets ``M_p``) and how
often the first input changes sign in the first negative half (60-100 % of the period:
the TRMS pitch's chatter at the thrust vertex).

    python scripts/measure_offset_free.py trms_step --fidelity lab --qd 1000
    python scripts/measure_offset_free.py trms_faults --fidelity thesis --qd 1000
    python scripts/measure_offset_free.py trms_step --fidelity lab --ki 20 3 \\
        --separation 0.05 0.6 --limit 0.5 4
    python scripts/measure_offset_free.py heli_square --fidelity thesis --start nominal \\
        --gain 10          # the shipped heli row; --scheme mmtla_offset_free: its own option
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

import numpy as np

from mmtla_control.core.offset_free import OffsetFreeSettings
from mmtla_control.runner import rows_for, run_scheme
from mmtla_control.scenario import load_scenario, resolve_scenario


def edge_overshoots(t: np.ndarray, y: np.ndarray, r: np.ndarray, half: float,
                   horizon: float) -> list[dict[str, float]]:
    """Per half period: the largest ``100 sgn(r) (y - r) / max|r|`` where ``|r| >= 5 %``
    of ``max|r|`` (the mask of ``M_p``), and when it happens."""
    A = float(np.max(np.abs(r)))
    o = np.sign(r) * (y - r)
    mask = np.abs(r) >= 0.05 * A
    out = []
    for k in range(int(round(horizon / half))):
        w = (t >= k * half) & (t < (k + 1) * half) & mask
        j = int(np.argmax(np.where(w, o, -np.inf)))
        out.append({"edge": k * half, "mp": round(100.0 * max(0.0, float(o[j])) / A, 2),
                    "at": round(float(t[j]), 3)})
    return out


def measure(name: str, scheme: str, fidelity: str, option: dict[str, Any] | str | None
            ) -> dict[str, Any]:
    """Figures per output of one run; ``option`` is an ``offset_free`` mapping (None: off,
    ``"scheme"``: the scheme's own)."""
    scn = load_scenario(resolve_scenario(name))
    spec = next(s for s in scn.schemes if s.name == scheme)
    if option != "scheme":
        off = None if option is None else OffsetFreeSettings.from_mapping(
            option, scn.spec.outputs, scn.spec.disturbance_states)
        spec = dataclasses.replace(spec, offset_free=off)
    run = run_scheme(scn, spec, fidelity)
    out: dict[str, Any] = {}
    res = run.result
    for i, row in enumerate(rows_for(scn, [run])):
        m = row["metrics"]
        fig = {k: m[k] for k in ("rmse", "mp", "ts", "ess", "ts_edge")}
        ref = scn.references[row["output"]]
        if row["output"] == scn.outputs[0] and ref.get("type") == "square":
            # how often the first input changes sign in the first negative half period
            per = float(ref["period"])
            w = (res.t >= 0.6 * per) & (res.t < per)
            fig["u_sign_changes"] = round(float(np.mean(np.diff(np.sign(res.u[w, 0])) != 0)), 4)
        if ref.get("type") == "square":
            fig["mp_per_edge"] = edge_overshoots(res.t, res.y[:, i], res.yd[:, i, 0],
                                                 0.5 * float(ref["period"]), scn.horizon)
        if "recovery" in row["extra"]:
            fig["recovery_s"] = [r["recovery_s"] for r in row["extra"]["recovery"]]
        out[row["output"]] = fig
    out["counters"] = {k: v for k, v in run.result.counters.items()
                       if k.startswith("integral")}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--fidelity", default="lab", choices=("thesis", "lab"))
    ap.add_argument("--scheme", default="mmtla")
    ap.add_argument("--qd", type=float, help="EKF disturbance-state intensity q")
    ap.add_argument("--ki", type=float, nargs="*", help="integral gains per output")
    ap.add_argument("--separation", type=float, nargs="*", help="per output (rad)")
    ap.add_argument("--limit", type=float, nargs="*", help="integrator clamp per output")
    ap.add_argument("--start", choices=("estimate", "nominal"),
                    help="where the dynamic extension starts (heli)")
    ap.add_argument("--gain", type=float, help="this scheme's first-level adaptation gain")
    ap.add_argument("--sigma-min", type=float, help="the controller's damped-pivot threshold")
    args = ap.parse_args(argv)
    option: dict[str, Any] = {}
    if args.start:
        option["start"] = args.start
    if args.gain:
        option["adaptation_gain"] = args.gain
    if args.sigma_min:
        option["sigma_min"] = args.sigma_min
    if args.qd:
        option["disturbance"] = {"q": args.qd}
    if args.ki:
        option["integral"] = {"ki": args.ki}
        for k in ("separation", "limit"):
            if getattr(args, k):
                option["integral"][k] = getattr(args, k)
    own = not option and args.scheme != "mmtla"
    print("offset_free", "(the scheme's own)" if own else json.dumps(option or None))
    print(json.dumps(measure(args.scenario, args.scheme, args.fidelity,
                             "scheme" if own else option or None)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
