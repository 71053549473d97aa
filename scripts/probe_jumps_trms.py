"""Probe jump-aware MMTLA's detector on the TRMS (no parameter change; not a test).

Wraps the mmtla scheme of a shipped TRMS scenario in :class:`JumpAwareScheme` and runs
it at the given fidelity, printing the counters (a noise-only run should re-seed zero
times) and the yaw/pitch RMSE beside thesis-exact MMTLA::

    python scripts/probe_jumps_trms.py trms_step --fidelity lab --horizon 100
    python scripts/probe_jumps_trms.py trms_faults --fidelity thesis --horizon 60 \
        --set drift=2 --set threshold=0.01 --set noise_tau=0.05 --set noise_floor=1e-4

With a scenario that has plant changes (``trms_faults``) it also prints the yaw's error
at the end and the detections around them.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from mmtla_control.runner import run_scheme
from mmtla_control.scenario import load_scenario, resolve_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--fidelity", default="lab")
    ap.add_argument("--horizon", type=float, default=100.0)
    ap.add_argument("--plain", action="store_true", help="also run thesis-exact MMTLA")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a jump_aware setting")
    a = ap.parse_args(argv)
    js: dict[str, object] = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        js[k] = v.lower() == "true" if v.lower() in ("true", "false") else float(v)
    scn = dataclasses.replace(load_scenario(resolve_scenario(a.scenario)), horizon=a.horizon)
    base = next(s for s in scn.schemes if s.name == "mmtla")
    specs = ([base] if a.plain else []) + [
        dataclasses.replace(base, name="mmtla_jump", jump_aware=js)]
    for spec in specs:
        run = run_scheme(scn, spec, a.fidelity)
        res = run.result
        rm = {o: float(np.sqrt(np.mean((res.yd[:, i, 0] - res.y[:, i]) ** 2)))
              for i, o in enumerate(scn.outputs)}
        c = res.counters
        print(f"{a.scenario} [{a.fidelity}] {spec.name}: rmse "
              + " ".join(f"{o} {v:.4f}" for o, v in rm.items())
              + " | final error " + " ".join(
                  f"{o} {res.yd[-1, i, 0] - res.y[-1, i]:+.4f}" for i, o in enumerate(scn.outputs))
              + (f" | det {c['detections']} at {c['detection_times']} pruned {c['pruned']}"
                 if "detections" in c else ""), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
