"""Compile every numba kernel ahead of a run, or load it from numba's cache.

``python -m mmtla_control.compile`` (run by the Makefile after installing) so that
the first experiment or node start does not pay the compilation (about 15 s on a
2-core machine, once; later imports load the cache in well under a second).
"""

from __future__ import annotations

import time

import numpy as np


def compile_all() -> list[str]:
    """Call each kernel once with the types the code uses; return what was warmed."""
    from .core.kernels import compile_all as core_kernels
    from .plants import heli, trms

    done = []
    core_kernels()
    done.append("core")
    x, u = np.full(6, 0.1), np.array([1.0, 0.5])
    for name, model, th in (("trms", trms.TRMSModel(), trms.NOMINAL_THETA),
                            ("heli", heli.HeliModel(), heli.NOMINAL_THETA)):
        model.regressor(x, u)
        model.f(x, u, th)
        model.rk4(x, u, th, 1e-3)
        model.jacobian(x, u, th)
        if name == "trms":
            model.control_terms(x, th)
        else:
            model.extension_terms(x, u, th)
        done.append(f"{name} model")
    for mod, cls in (("trms_sim.model", "TRMSPlant"), ("heli_sim.model", "HeliPlant")):
        try:
            plant_cls = getattr(__import__(mod, fromlist=[cls]), cls)
        except ImportError:  # the simulator package is not installed
            continue
        for fidelity in ("thesis", "lab"):
            plant_cls(fidelity=fidelity).step(np.array([1.0, 0.5]), 1e-3)
        done.append(mod.split(".")[0])
    return done


def main() -> None:
    t0 = time.perf_counter()
    done = compile_all()
    print(f"numba kernels ready ({', '.join(done)}) in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
