"""Compile every numba kernel ahead of a run, or load it from numba's cache.

``python -m mmtla_control.compile`` (run by the Makefile after installing) so that
the first experiment or node start does not pay the compilation (about 15 s on a
2-core machine, once; later imports load the cache in well under a second).
"""

from __future__ import annotations

import time

import numpy as np


def compile_all(plants: tuple[str, ...] = ("trms", "heli")) -> list[str]:
    """Call each kernel once with the types the code uses; return what was warmed.

    The nodes call it for their own plant before they start: numba loads a cached
    kernel at its first call (LLVM start-up included, about a second a process on
    this machine), which would otherwise stall the first control steps, in real time
    for longer than the whole start-up (measured: misses after a 1 s warm-up).
    """
    from .core.kernels import compile_all as core_kernels
    from .registry import PLANTS

    done = []
    core_kernels()
    done.append("core")
    x, u = np.full(6, 0.1), np.array([1.0, 0.5])
    for name in ("trms", "heli"):
        if name not in plants:
            continue
        model, th = PLANTS[name].model({}), PLANTS[name].nominal_theta
        model.regressor(x, u)
        model.f(x, u, th)
        model.rk4(x, u, th, 1e-3)
        model.jacobian(x, u, th)
        # the EKF's fused RK4 + covariance step (its first call in a node otherwise took
        # 34 ms of the first real-time periods, measured)
        model.ekf_predict(x, u, th, 1e-3, np.eye(6), np.eye(6) * 1e-3)
        if name == "trms":
            model.control_terms(x, th)
        else:
            model.extension_terms(x, u, th)
        done.append(f"{name} model")
    for mod, cls in (("trms_sim.model", "TRMSPlant"), ("heli_sim.model", "HeliPlant")):
        if mod.split("_")[0] not in plants:
            continue
        try:
            plant_cls = getattr(__import__(mod, fromlist=[cls]), cls)
        except ImportError:  # the simulator package is not installed
            continue
        for fidelity in ("thesis", "lab"):
            plant_cls(fidelity=fidelity).step(np.array([1.0, 0.5]), 1e-3)
        done.append(mod.split(".")[0])
        _compiled_loop(mod.split("_")[0], plant_cls)
        done.append(f"{mod.split('_')[0]} compiled loop")
    return done


def _compiled_loop(name: str, plant_cls: type) -> None:
    """Two periods of the compiled loop with the plant's kernels (compiles or loads them)."""
    from .core import EstimatorBank, Scheme, SecondLevelWeights
    from .core.compiled_loop import simulate_mimo_compiled
    from .core.ekf import ContinuousDiscreteEKF
    from .core.linearizing import DynamicExtensionController, MIMOLinearizingController
    from .core.reference import MultiReference, Step
    from .plants import heli, trms

    mod = trms if name == "trms" else heli
    model = trms.TRMSModel() if name == "trms" else heli.HeliModel()
    bank = EstimatorBank(model, -np.eye(6), 1.0, mod.BOX_LOWER, mod.BOX_UPPER,
                         mod.THESIS_MODELS)
    if name == "trms":
        ctrl: object = MIMOLinearizingController(model, [[60, 45, 30], [15, 30, 15]])
        order, measured = 3, [0, 2]
    else:
        ctrl = DynamicExtensionController(model, [[16, 32, 24, 8]] * 2, 1e-3)
        order, measured = 4, [0, 2, 4]
    simulate_mimo_compiled(plant_cls(fidelity="lab"), Scheme("s", bank, SecondLevelWeights(4)),
                           ctrl, MultiReference((Step(0.1), Step(0.1))), order, 2e-3, 1e-3,
                           ContinuousDiscreteEKF(model, measured), "nominal", mod.NOMINAL_THETA)


def main() -> None:
    t0 = time.perf_counter()
    done = compile_all()
    print(f"numba kernels ready ({', '.join(done)}) in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
