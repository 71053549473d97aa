#!/usr/bin/env python3
"""MIMO benchmark: a 100 s run with EKF and N = 4 at a 1 ms step; prints figures.

For the TRMS (step 0.5 / 1 rad) or the helicopter (square-wave model following):
the real-time factor (target at least 10x, stretch 50x), the time per control
step of each component (plant, EKF, bank, weights, controller), and for the TRMS
the estimator-bank step for N = 4, 17 and 64 models (17: an enclosing simplex of
the 16-parameter box; 64: a Sobol design).

With ``--compiled`` the same run also goes through the compiled loop
(:func:`~mmtla_control.core.compiled_loop.simulate_mimo_compiled`, one numba call
for the whole horizon; target at least 100x): both real-time factors are
printed (wall clock of the loop; and the process CPU time of the whole run,
set-up included, which a loaded machine distorts less), and the largest
difference between the two runs' trajectories. Its compilation is not timed (a
first untimed 1 s run loads or compiles it).

Usage: ``python scripts/bench_mimo.py [--plant trms|heli] [--horizon 100] [--compiled]
[--repeat R]``
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from heli_sim.model import HeliPlant
from mmtla_control.core import EstimatorBank, Scheme, SecondLevelWeights
from mmtla_control.core.compiled_loop import simulate_mimo_compiled
from mmtla_control.core.ekf import ContinuousDiscreteEKF
from mmtla_control.core.linearizing import DynamicExtensionController, MIMOLinearizingController
from mmtla_control.core.loop import simulate_mimo
from mmtla_control.core.placement import enclosing_simplex, low_discrepancy
from mmtla_control.core.reference import FilteredSquare, MultiReference, Step
from mmtla_control.plants import heli
from mmtla_control.plants.trms import BOX_LOWER, BOX_UPPER, NOMINAL_THETA, THESIS_MODELS, TRMSModel
from trms_sim.model import TRMSPlant

A_OBS = np.diag([-3.0, -8.0, -3.0, -3.0, -8.0, -3.0])


def run(plant: str, horizon: float, loop=simulate_mimo):
    """One 100 s (``horizon``) EKF + N = 4 MMTLA run of ``plant`` through ``loop``."""
    if plant == "trms":
        model = TRMSModel()
        bank = EstimatorBank(model, A_OBS, 100.0, BOX_LOWER, BOX_UPPER, THESIS_MODELS)
        scheme = Scheme("mmtla", bank, weights=SecondLevelWeights(4, 1000.0))
        return loop(TRMSPlant(fidelity="thesis"), scheme,
                    MIMOLinearizingController(model, [[60, 45, 30], [15, 30, 15]], 2.5),
                    MultiReference((Step(0.5), Step(1.0))), 3, horizon, 1e-3,
                    ContinuousDiscreteEKF(model, [0, 2]), "nominal", NOMINAL_THETA,
                    record_every=10)
    hm = heli.HeliModel()
    bank = EstimatorBank(hm, np.diag([-1.0, -2.0, -1.0, -2.0, -1.0, -2.0]), 1.0,
                         heli.BOX_LOWER, heli.BOX_UPPER, heli.THESIS_MODELS)
    scheme = Scheme("mmtla", bank, weights=SecondLevelWeights(4, 1000.0))
    return loop(HeliPlant(fidelity="thesis"), scheme,
                DynamicExtensionController(hm, [[16, 32, 24, 8]] * 2, 1e-3),
                MultiReference((FilteredSquare(0.3, 50.0, 1.0),
                                FilteredSquare(0.8, 50.0, 1.0))), 4,
                horizon, 1e-3, ContinuousDiscreteEKF(hm, [0, 2, 4]), "nominal",
                heli.NOMINAL_THETA, record_every=10, outputs=(0, 2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--horizon", type=float, default=100.0)
    ap.add_argument("--plant", choices=["trms", "heli"], default="trms")
    ap.add_argument("--compiled", action="store_true",
                    help="also run the compiled loop and print both real-time factors")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs of the compiled loop (each factor is printed)")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, numpy {np.__version__}, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    res = run(args.plant, args.horizon)
    steps = int(round(args.horizon / 1e-3))
    print(f"{args.plant} run, {args.horizon:g} s at 1 ms, EKF + N = 4 MMTLA: "
          f"{res.wall_time:.2f} s wall = {args.horizon / res.wall_time:.1f}x real time")
    for k, v in res.timing.items():
        print(f"  {k:10s} {v / steps * 1e6:7.1f} us/step")
    other = res.wall_time - sum(res.timing.values())
    print(f"  {'loop':10s} {other / steps * 1e6:7.1f} us/step (recording, bookkeeping)")
    if args.compiled:
        run(args.plant, 1.0, simulate_mimo_compiled)  # load (or compile) the kernels
        for _ in range(args.repeat):
            cpu = time.process_time()
            rc = run(args.plant, args.horizon, simulate_mimo_compiled)
            cpu = time.process_time() - cpu
            diff = max(float(np.max(np.abs(getattr(res, f) - getattr(rc, f))))
                       for f in ("x", "xhat", "u", "theta_c", "theta_bank", "w"))
            print(f"{args.plant} compiled loop: {rc.wall_time:.3f} s wall = "
                  f"{args.horizon / rc.wall_time:.1f}x real time "
                  f"({rc.wall_time / steps * 1e6:.2f} us/step; "
                  f"{res.wall_time / rc.wall_time:.1f}x the Python loop); CPU time of the "
                  f"whole run incl. set-up {cpu:.3f} s = {args.horizon / cpu:.1f}x; "
                  f"max |difference| {diff:.1e}")
    if args.plant != "trms":
        return
    model = TRMSModel()
    x = np.array([0.1, 0.0, 0.2, 0.1, 1.0, 0.5])
    u = np.array([1.0, 0.3])
    base = None
    for N in (4, 17, 64):
        if N == 4:
            th0 = THESIS_MODELS
        elif N == 17:
            th0 = enclosing_simplex(BOX_LOWER, BOX_UPPER)
        else:
            th0 = low_discrepancy(BOX_LOWER, BOX_UPPER, 64, seed=0)
        lo, hi = np.minimum(th0.min(0), BOX_LOWER), np.maximum(th0.max(0), BOX_UPPER)
        b = EstimatorBank(model, A_OBS, 100.0, lo, hi, th0)
        b.reset(x)
        for _ in range(100):
            b.step(x, u, 1e-3)
        reps = 3000
        t0 = time.perf_counter()
        for _ in range(reps):
            b.step(x, u, 1e-3)
        t = (time.perf_counter() - t0) / reps
        base = base or t
        print(f"bank step N = {N:2d}: {t * 1e6:6.1f} us ({t / base:4.2f}x N = 4)")


if __name__ == "__main__":
    main()
