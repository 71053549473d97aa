#!/usr/bin/env python3
"""Benchmarks of the ROS-free core; prints figures, asserts nothing.

* wall time of the whole ``mmtla-sim tables`` run (target: under 60 s here);
* cost of one estimator-bank step for N = 2 ... 64 models (target: N = 64 at most
  3x the cost of N = 2), for the linear bank of the robot arm (p = 2) and for a
  16-parameter bank of the TRMS's size;
* the second-level weight step for the same N.

Usage: ``python scripts/bench_core.py [--skip-tables]``
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import time

import numpy as np

from mmtla_control.core.bank import EstimatorBank
from mmtla_control.core.weights import SecondLevelWeights
from mmtla_control.plants.siso import RobotArm


class Wide:
    """A linear-regressor model with n = 6 states and p = 16 parameters (TRMS-sized)."""

    n, p = 6, 16

    def __init__(self) -> None:
        self._W = np.random.default_rng(0).normal(size=(6, 16))

    def regressor(self, x, u):
        return np.zeros(6) + float(np.sum(u)), self._W * (1.0 + 0.01 * x[0])


def time_bank(model, N: int, reps: int) -> float:
    rng = np.random.default_rng(1)
    lo, hi = -10.0 * np.ones(model.p), 10.0 * np.ones(model.p)
    bank = EstimatorBank(model, -5.0 * np.eye(model.n), 1.0, lo, hi,
                         rng.uniform(lo, hi, size=(N, model.p)))
    bank.reset(np.zeros(model.n))
    x = rng.normal(size=model.n) * 0.1
    for _ in range(50):
        bank.step(x, 0.1, 1e-3)
    t0 = time.perf_counter()
    for _ in range(reps):
        bank.step(x, 0.1, 1e-3)
    return (time.perf_counter() - t0) / reps


def time_weights(N: int, n: int, reps: int, method: str) -> float:
    rng = np.random.default_rng(2)
    w = SecondLevelWeights(N, 1000.0, method=method)
    E = rng.normal(size=(N, n)) * 1e-2
    t0 = time.perf_counter()
    for _ in range(reps):
        w.step(E, 1e-3)
    return (time.perf_counter() - t0) / reps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--skip-tables", action="store_true")
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    if not args.skip_tables:
        from mmtla_control.tools.sim_cli import main as sim_main

        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            sim_main(["tables"])
        print(f"mmtla-sim tables (4 cases, 12 runs, 2 workers): {time.perf_counter() - t0:.1f} s")
    for name, model in (("robot arm, n=3 p=2", RobotArm()), ("TRMS-sized, n=6 p=16", Wide())):
        base = None
        print(f"bank step, {name}:")
        for N in (2, 4, 8, 17, 64):
            t = time_bank(model, N, 3000)
            base = base or t
            print(f"  N = {N:3d}: {t * 1e6:7.1f} us/step  ({t / base:4.2f}x N=2)")
    for method in ("gradient", "algebraic"):
        print(f"weight step ({method}, n = 6):")
        base = None
        for N in (2, 4, 17, 64):
            t = time_weights(N, 6, 2000, method)
            base = base or t
            print(f"  N = {N:3d}: {t * 1e6:7.1f} us/step  ({t / base:4.2f}x N=2)")


if __name__ == "__main__":
    main()
