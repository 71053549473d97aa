"""Why the TRMS yaw settles off its set point: EKF states against the true ones.

Runs one scheme of a TRMS scenario in process (``mmtla_control.runner``) and
prints, at chosen instants, the true states beside the EKF's estimate, the virtual
inputs and their terms, and the steady-state (DC) balance of the yaw equation in the
rig and in the controller's model. The evidence of ``docs/control.md``.

    python scripts/probe_offsets.py                          # trms_step at lab fidelity
    python scripts/probe_offsets.py --scenario trms_faults --fidelity thesis --at 29 59
    python scripts/probe_offsets.py --scheme single
    python scripts/probe_offsets.py --scenario trms_square --scheme mmtla_offset_free --at 40 54 58
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from mmtla_control.core.linearizing import virtual_input
from mmtla_control.runner import build_parts, run_scheme
from mmtla_control.scenario import load_scenario, resolve_scenario

STATES = ("pitch", "pitch rate", "yaw", "yaw rate", "main mom.", "tail mom.")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="trms_step")
    ap.add_argument("--fidelity", default="lab", choices=("thesis", "lab"))
    ap.add_argument("--scheme", default="mmtla")
    ap.add_argument("--at", type=float, nargs="*", default=[20.0, 29.9],
                    help="instants (s) to print")
    ap.add_argument("--sigma-min", type=float,
                    help="override the scheme's offset_free.sigma_min (damped pivot)")
    args = ap.parse_args(argv)
    scn = load_scenario(resolve_scenario(args.scenario))
    spec = next((s for s in scn.schemes if s.name == args.scheme), None)
    if spec is None:
        ap.error(f"no scheme {args.scheme!r} in {args.scenario}")
    if args.sigma_min is not None:
        if spec.offset_free is None:
            ap.error(f"scheme {args.scheme!r} has no offset_free option")
        spec = dataclasses.replace(spec, offset_free=dataclasses.replace(
            spec.offset_free, sigma_min=args.sigma_min))
    run = run_scheme(scn, spec, args.fidelity)
    res = run.result
    parts = build_parts(scn, spec)  # the controller's model and gains, unchanged
    model, ctrl = parts.model, parts.controller
    print(f"{args.scenario} [{args.fidelity}] scheme {args.scheme}: "
          f"e_ss pitch {run.metrics['pitch']['ess']:.4f}, yaw {run.metrics['yaw']['ess']:.4f}")
    for t in args.at:
        k = int(np.searchsorted(res.t, t))
        k = min(k, res.t.size - 1)
        x, xh, th, u, yd = res.x[k], res.xhat[k], res.theta_c[k], res.u[k], res.yd[k]
        print(f"\nt = {res.t[k]:.3f} s, u = [{u[0]:.4f}, {u[1]:.4f}] V")
        print(f"  {'state':<11}{'true':>10}{'EKF':>10}{'EKF-true':>10}")
        for i, name in enumerate(STATES):
            print(f"  {name:<11}{x[i]:>10.4f}{xh[i]:>10.4f}{xh[i] - x[i]:>10.4f}")
        B, A, yh = model.control_terms(xh, th)
        Bt, At, yh_true = model.control_terms(x, res.theta_true[k])
        # the linearizing law u = A^-1 (v - B) at the estimate against the rig's terms
        # (square pitch: the pivot A_11 and the restoring term B_1 after an unreachable half)
        print(f"  law terms: pitch pivot A11 {A[0, 0]:.4f} (rig {At[0, 0]:.4f}), B1 "
              f"{B[0]:.4f} (rig {Bt[0]:.4f}); yaw pivot A22 {A[1, 1]:.4f} "
              f"(rig {At[1, 1]:.4f}), B2 {B[1]:.4f} (rig {Bt[1]:.4f})")
        for i, out in enumerate(scn.outputs):
            c = ctrl.c[i]
            v = virtual_input(c, yd[i], yh[i])
            terms = c * (yd[i][:3] - yh[i])
            print(f"  {out}: v = {v:.4f} = yd''' {yd[i][3]:.4f} + c1 e {terms[0]:.4f} "
                  f"+ c2 e' {terms[1]:.4f} + c3 e'' {terms[2]:.4f}; "
                  f"y'' model(EKF, theta_c) {yh[i][2]:.4f}, true {yh_true[i][2]:.4f}")
        # Where the offset comes from: at rest v = 0 balances c1 (yd - yhat) against
        # c2 yhat' (the phantom rate), so yd - y = (c2/c1) yhat' + (yhat - y).
        for i, (out, j) in enumerate(zip(scn.outputs, (0, 2))):
            c1, c2 = ctrl.c[i][0], ctrl.c[i][1]
            rate = (c2 / c1) * xh[j + 1]
            err = xh[j] - x[j]
            off = yd[i][0] - x[j]
            print(f"  {out} offset yd - y = {off:+.4f} = (c2/c1) EKF rate {rate:+.4f} "
                  f"+ EKF angle error {err:+.4f} (rest {off - rate - err:+.4f}: the c3 and "
                  "v terms)")
        thn, tht = parts.nominal, res.theta_true[k]
        print(f"  tail momentum at rest: EKF model th16/th15 u_h = "
              f"{thn[15] / thn[14] * u[1]:.4f}, rig {tht[15] / tht[14] * u[1]:.4f}, "
              f"true {x[5]:.4f}")
        x5, x6 = x[4], x[5]
        tail = tht[7] * x6 * x6 + tht[8] * x6
        cross = tht[10] * x5 * x5 + tht[11] * x5  # the model's 1.75 kc M1 / l2
        print(f"  yaw torques at the true momenta: tail {tail:.4f}; cross reaction in the "
              f"model (gain T0/Tp = 1.75) {cross:.4f}" + (
                  f", in the rig at rest (DC gain 1) {cross / 1.75:.4f}"
                  if args.fidelity == "lab" else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
