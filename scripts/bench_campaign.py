#!/usr/bin/env python3
"""Campaign benchmark: runs per second on 1 and 2 LocalCluster workers, and worker memory.

A TRMS campaign (``trms_theta`` at thesis fidelity: constants drawn +-10 %, MMTLA and
the single model, so one run is two closed-loop simulations of ``--horizon`` s; or
another shipped ``--spec``, at its first fidelity) runs
on a LocalCluster of 1 and then of 2 worker processes (started before the clock, so
the figures are the campaign's, not the cluster's start-up). Prints runs/s for each,
the speed-up, a projection for 1000 runs, and each worker's resident memory after
every batch (first, largest, last), which stays flat if a worker leaks nothing.

Usage: ``python scripts/bench_campaign.py [--runs 8] [--horizon 30] [--workers 1 2]
[--spec trms_theta]`` (``--runs`` per cell of the spec)
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import psutil
import yaml

from mmtla_control.campaign import parse_spec, run_campaign, shipped_specs
from mmtla_control.campaign.execute import local_cluster


def _spec(name: str, runs: int, horizon: float, batch: int) -> object:
    raw = yaml.safe_load(shipped_specs()[name].read_text())
    raw.update(runs=runs, horizon=horizon, batch_size=batch, name="bench_campaign")
    if raw.get("fidelity"):
        raw["fidelity"] = raw["fidelity"][:1]
    return parse_spec(raw, "bench_campaign")


def _bench(n_workers: int, spec: object) -> tuple[float, dict[int, list[float]]]:
    from distributed import Client

    cluster = local_cluster(n_workers)
    client = Client(cluster)
    pids = list(client.run(os.getpid).values())
    procs = {pid: psutil.Process(pid) for pid in pids}
    rss: dict[int, list[float]] = {pid: [p.memory_info().rss / 2**20] for pid, p in procs.items()}

    def sample(path: Path, runs: list[int]) -> None:
        for pid, p in procs.items():
            rss[pid].append(p.memory_info().rss / 2**20)

    try:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            run_campaign(spec, out, scheduler=cluster.scheduler_address, on_part=sample)
            wall = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    return wall, rss


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=8, help="runs per campaign (default 8)")
    ap.add_argument("--horizon", type=float, default=30.0, help="horizon of a run [s]")
    ap.add_argument("--batch-size", type=int, default=1, help="runs per Dask task")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--spec", default="trms_theta",
                    help="shipped spec to time (default trms_theta; its first fidelity only)")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    spec = _spec(args.spec, args.runs, args.horizon, args.batch_size)
    sims = spec.total * len(next(iter(spec.bases.values())).schemes)
    print(f"campaign: {spec.total} runs of {args.spec} over {args.horizon:g} s (first fidelity, "
          f"{sims} simulations), batch size {args.batch_size}")
    rate = {}
    for n in args.workers:
        wall, rss = _bench(n, spec)
        rate[n] = spec.total / wall
        print(f"{n} worker(s): {wall:.1f} s, {rate[n]:.3f} runs/s "
              f"({rate[n] * sims / spec.total * args.horizon:.1f} simulated s per s); 1000 runs "
              "would take "
              f"{1000 / rate[n] / 60:.1f} min")
        for i, series in enumerate(rss.values()):
            after = series[1:]
            quart = "/".join(f"{after[int(q * (len(after) - 1))]:.0f}" for q in (0.25, 0.5, 0.75))
            print(f"  worker {i} RSS [MiB] after each batch: first {after[0]:.0f}, at 25/50/75 % "
                  f"{quart}, max {max(after):.0f}, last {after[-1]:.0f} "
                  f"(before the first task {series[0]:.0f}; {len(after)} samples)")
    if 1 in rate and 2 in rate:
        print(f"speed-up 2 workers / 1: {rate[2] / rate[1]:.2f}x")


if __name__ == "__main__":
    main()
