"""Measure offset-free settings on a shipped rig scenario (in process).

Runs the scenario's ``mmtla`` scheme (or ``--scheme``) with the offset-free option
given on the command line (``core.offset_free``; the shipped ``mmtla_offset_free``
rows use ``--qd 1000`` on the TRMS, ``--ki 2 2 --separation 0.05 0.1 --limit 0.5 0.5``
on the helicopter) and prints per output RMSE, M_p, t_s, e_ss, ts_edge and the fault
recovery, as the rows of ``mmtla-sim`` give them.

    python scripts/measure_offset_free.py trms_step --fidelity lab --qd 1000
    python scripts/measure_offset_free.py trms_faults --fidelity thesis --qd 1000
    python scripts/measure_offset_free.py trms_step --fidelity lab --ki 20 3 \\
        --separation 0.05 0.6 --limit 0.5 4
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

from mmtla_control.core.offset_free import OffsetFreeSettings
from mmtla_control.runner import rows_for, run_scheme
from mmtla_control.scenario import load_scenario, resolve_scenario


def measure(name: str, scheme: str, fidelity: str, option: dict[str, Any] | None
            ) -> dict[str, Any]:
    """Figures per output of one run; ``option`` is an ``offset_free`` mapping (None: off)."""
    scn = load_scenario(resolve_scenario(name))
    spec = next(s for s in scn.schemes if s.name == scheme)
    off = None if option is None else OffsetFreeSettings.from_mapping(
        option, scn.spec.outputs, scn.spec.disturbance_states)
    spec = dataclasses.replace(spec, offset_free=off)
    run = run_scheme(scn, spec, fidelity)
    out: dict[str, Any] = {}
    for row in rows_for(scn, [run]):
        m = row["metrics"]
        fig = {k: m[k] for k in ("rmse", "mp", "ts", "ess", "ts_edge")}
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
    args = ap.parse_args(argv)
    option: dict[str, Any] = {}
    if args.qd:
        option["disturbance"] = {"q": args.qd}
    if args.ki:
        option["integral"] = {"ki": args.ki}
        for k in ("separation", "limit"):
            if getattr(args, k):
                option["integral"][k] = getattr(args, k)
    print("offset_free", json.dumps(option or None))
    print(json.dumps(measure(args.scenario, args.scheme, args.fidelity, option or None)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
