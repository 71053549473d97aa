"""Probe jump-aware MMTLA's detector on the TRMS (no parameter change; not a test).

Wraps the mmtla scheme of a shipped TRMS scenario in :class:`JumpAwareScheme` and runs
it at the given fidelity, printing the counters (a noise-only run should re-seed zero
times) and the yaw/pitch RMSE beside thesis-exact MMTLA::

    python scripts/probe_jumps_trms.py trms_step --fidelity lab --horizon 100
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from mmtla_control import mimo_runner
from mmtla_control.core.jump import JumpAwareScheme, JumpSettings
from mmtla_control.scenario import resolve_scenario
from mmtla_control.scenario_mimo import load_mimo_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--fidelity", default="lab")
    ap.add_argument("--horizon", type=float, default=100.0)
    ap.add_argument("--plain", action="store_true", help="also run thesis-exact MMTLA")
    a = ap.parse_args(argv)
    from trms_sim import make_plant

    build = mimo_runner._build
    for jump in ([False] if a.plain else []) + [True]:
        def wrapped(scn, spec, model, jump=jump):
            s = build(scn, spec, model)
            return JumpAwareScheme(s.name + "_jump", s.bank, s.weights, JumpSettings()) \
                if jump else s
        mimo_runner._build = wrapped
        scn = load_mimo_scenario(resolve_scenario(a.scenario))
        scn.horizon = a.horizon
        spec = next(s for s in scn.schemes if s.name == "mmtla")
        run = mimo_runner.run_mimo(scn, spec, make_plant, a.fidelity)
        res = run.result
        rm = {o: float(np.sqrt(np.mean((res.yd[:, i, 0] - res.y[:, i]) ** 2)))
              for i, o in enumerate(scn.outputs)}
        c = res.counters
        print(f"{a.scenario} [{a.fidelity}] {'jump' if jump else 'mmtla'}: rmse "
              + " ".join(f"{o} {v:.4f}" for o, v in rm.items())
              + (f" | det {c['detections']} at {c['detection_times']} pruned {c['pruned']}"
                 if jump else ""), flush=True)
    mimo_runner._build = build
    return 0


if __name__ == "__main__":
    sys.exit(main())
