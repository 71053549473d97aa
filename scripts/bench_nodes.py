#!/usr/bin/env python3
"""Node-suite benchmark: lockstep loop rate of the five-process TRMS loop; prints figures.

Starts the plant, EKF, estimator-bank (N = 4), weights and controller nodes as
processes (``--executor single|events``, loopback DDS, a private ROS_DOMAIN_ID), runs
``--steps`` lockstep steps and reports control steps per second (target at least
500 on this 2-core machine, stretch 1000). The rate is the plant's own measure, from
its ``start`` service to the last command of the horizon (on ``/diagnostics``); by
default this process follows only ``/diagnostics`` (``--watch diagnostics``) so that it
takes no CPU per step from the two cores; ``--watch cmd`` also receives and checks every
command here, as the integration tests do (a sixth subscriber, and slower).

Usage: ``python scripts/bench_nodes.py [--steps 3000] [--cpus 0:1] [--cpu-dma-latency 0]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np
from rosproc import add_process_options, process_settings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--scheme", default="mmtla")
    ap.add_argument("--executor", choices=["single", "events"], default=None,
                    help="rclpy executor of the node processes (default: the nodes' default)")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="run the node processes under SCHED_FIFO at this priority (root)")
    ap.add_argument("--no-sim-time", action="store_true",
                    help="loop nodes on the wall clock (default: use_sim_time, as "
                         "mmtla-experiment runs them; each then also takes every /clock)")
    ap.add_argument("--watch", choices=["diagnostics", "cmd"], default="diagnostics",
                    help="what this process subscribes to (see above)")
    add_process_options(ap)
    args = ap.parse_args()
    node_env, settings = process_settings(ap, args)
    if args.executor:
        os.environ["MMTLA_EXECUTOR"] = args.executor
    if args.rt_priority:
        os.environ["MMTLA_RT_PRIORITY"] = str(args.rt_priority)
    from test_nodes_lockstep import Loop  # the integration tests' harness

    from mmtla_control.nodes.executors import DEFAULT_EXECUTOR

    kind = os.environ.get("MMTLA_EXECUTOR") or DEFAULT_EXECUTOR
    print(f"{os.cpu_count()} cores; {args.steps} lockstep steps of the five-node TRMS loop "
          f"({args.scheme}, N = {4 if args.scheme == 'mmtla' else 1}, {kind} executor"
          + (f", SCHED_FIFO priority {args.rt_priority}" if args.rt_priority else "")
          + (", wall clock" if args.no_sim_time else ", sim time") + settings + ")")
    loop = Loop(args.scheme, args.steps, 90 + os.getpid() % 40, watch=args.watch,
                sim_time=not args.no_sim_time, node_env=node_env)
    try:
        loop.start()
        t0 = time.perf_counter()
        loop.spin_until(args.steps, timeout=600)
        wall = time.perf_counter() - t0
    finally:
        codes = loop.close()
    for name, code in codes.items():  # a node that did not stop cleanly: say why
        if code != 0:
            tail = loop.procs.output(name).strip().splitlines()[-15:]
            print(f"{name} exited with {code}; its last output:\n  " + "\n  ".join(tail))
    rate = float(loop.plant_status.get("lockstep_steps_per_s", "nan"))
    if args.watch == "cmd":
        steps = len(loop.cmds)
        u = np.array([loop.cmds[k] for k in sorted(loop.cmds)])
        print(f"seen here: {steps} commands in {wall:.2f} s, all finite: "
              f"{bool(np.all(np.isfinite(u)))}")
        rate = steps / wall
    print(f"lockstep loop rate: {rate:.0f} steps/s ({args.steps} steps; target >= 500, "
          f"stretch 1000; watching {args.watch}); exit codes {codes}")


if __name__ == "__main__":
    main()
