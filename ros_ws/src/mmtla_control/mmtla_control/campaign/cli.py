"""``mmtla-sim campaign SPEC.yaml --out DIR``: run a Monte Carlo campaign and summarize it.

Exit codes: 0 done; 1 a scheduler that does not answer, or batches lost with their
worker (``--resume`` retries them); 2 a bad spec or output directory (before any run).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "main", "run"]


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The campaign's options (shared by ``mmtla-sim campaign`` and :func:`main`)."""
    ap.add_argument("spec", help="campaign spec (YAML file or shipped name, e.g. siso_jumps)")
    ap.add_argument("--out", required=True, help="output directory (runs.parquet, summary.md, "
                    "plots/, parts/)")
    ap.add_argument("--workers", type=int, default=2,
                    help="worker processes of the local Dask cluster (default 2; 0: run in "
                         "this process without Dask)")
    ap.add_argument("--scheduler", default=None,
                    help="address of a running Dask scheduler, e.g. tcp://HOST:8786 (then "
                         "--workers is ignored)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the campaign in --out: skip the runs already there")
    ap.add_argument("--runs", type=int, default=None,
                    help="runs per cell, in place of the spec's (a smaller or larger campaign "
                         "of the same spec; --resume needs the same value)")
    ap.add_argument("--timeout", type=float, default=10.0,
                    help="seconds to wait for the scheduler (default 10)")
    ap.add_argument("--no-plots", action="store_true", help="write no PNG plots")


def run(args: argparse.Namespace) -> int:
    """Run the campaign the parsed ``args`` describe; return the exit code."""
    from .errors import CampaignError, SchedulerUnreachable
    from .execute import run_campaign
    from .spec import load_spec
    from .stats import comparisons, summary_markdown

    if args.workers < 0:
        print("mmtla-sim campaign: --workers: expected an integer >= 0", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        spec = load_spec(args.spec, args.runs)
        res = run_campaign(spec, args.out, args.workers, args.scheduler, args.resume,
                           args.timeout)
    except CampaignError as exc:
        print(f"mmtla-sim campaign: {exc}", file=sys.stderr)
        return 2
    except SchedulerUnreachable as exc:
        print(f"mmtla-sim campaign: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out)
    comps = comparisons(res.table)
    plots: list[str] = []
    if not args.no_plots:
        from .plots import plot_comparisons

        plots = [f"plots/{p}" for p in plot_comparisons(comps, out / "plots")]
    (out / "summary.md").write_text(summary_markdown(spec, res.table, comps, plots))
    wall = time.perf_counter() - start
    where = args.scheduler or (f"{args.workers} local worker(s)" if args.workers else
                               "in process")
    print(f"[mmtla-sim campaign] {spec.name}: {res.ran} run(s) in {wall:.1f} s on {where}"
          f" ({res.skipped} already in {out}); {res.table.num_rows} rows -> "
          f"{out / 'runs.parquet'}, {out / 'summary.md'}")
    for runs, err in res.failed_batches:
        print(f"mmtla-sim campaign: batch of runs {runs[0]}..{runs[-1]} lost: {err} "
              "(--resume retries it)", file=sys.stderr)
    return 1 if res.failed_batches else 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the campaign command (``mmtla-sim campaign`` calls :func:`run`)."""
    ap = argparse.ArgumentParser(prog="mmtla-sim campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
