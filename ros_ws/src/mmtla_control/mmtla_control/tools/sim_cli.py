"""``mmtla-sim``: run scenarios in process and print the thesis tables side by side.

Any plant of the registry (``mmtla_control.registry.PLANTS``): one loader and one
runner; a rig's tables run at each of its fidelity levels.

Examples::

    mmtla-sim run case_3_1 --json out/case_3_1.json --plots out/plots
    mmtla-sim tables --json out/tables.json --plots out/plots
    mmtla-sim tables --plant trms --horizon 5 --json out/trms.json
    mmtla-sim list
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from ..core.metrics import METRIC_KEYS
from ..scenario import ScenarioError, builtin_scenarios, load_scenario, resolve_scenario

__all__ = ["HELI_TABLES", "SISO_TABLES", "TABLES", "TRMS_TABLES", "format_table", "main"]

#: The thesis's single-input tables, in order.
SISO_TABLES = ("case_3_1", "case_3_2", "case_4_1", "case_4_2")
#: The TRMS tables (5.2-5.7), each run at both fidelity levels.
TRMS_TABLES = ("trms_step", "trms_sine", "trms_square")
HELI_TABLES = ("heli_square",)
#: ``tables --plant`` -> its scenarios
TABLES = {"siso": SISO_TABLES, "trms": TRMS_TABLES, "heli": HELI_TABLES}

_LABELS = {"mp": "M_p [%]", "mu": "M_u [%]", "ts": "t_s [s]", "ess": "e_ss", "tc": "t_c [s]",
           "tv": "TV", "ce": "CE", "rmse": "RMSE", "ise": "ISE", "iae": "IAE"}


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return "/".join(_fmt(x) for x in v)
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        a = abs(v)
        if a >= 1000:
            return f"{v:.3g}"
        if a >= 100:
            return f"{v:.1f}"
        if a >= 1:
            return f"{v:.2f}"
        return f"{v:.4f}"
    return str(v)


def format_table(rows: list[dict[str, Any]], title: str) -> str:
    """One thesis table: a column pair (ours, thesis) per scheme, a line per metric."""
    w0 = 10
    cols = [(r["label"], r["metrics"], r["thesis"] or {}) for r in rows]
    width = max(18, max(len(c[0]) for c in cols) // 2 + 1)
    lines = [title]
    lines.append(" " * w0 + "".join(f"{c[0][: 2 * width - 1]:<{2 * width}}" for c in cols))
    lines.append(f"{'metric':<{w0}}" + "".join(f"{'ours':<{width}}{'thesis':<{width}}"
                                               for _ in cols))
    for k in METRIC_KEYS:
        line = f"{_LABELS[k]:<{w0}}"
        for _, ours, th in cols:
            line += f"{_fmt(ours.get(k)):<{width}}{_fmt(th.get(k)):<{width}}"
        lines.append(line.rstrip())
    for r in rows:
        ex = r.get("extra") or {}
        if "hull" not in ex:
            continue
        hull = ", ".join(f"{h['theta']}: {'inside' if h['inside'] else 'outside'}"
                         f" (distance {h['distance']:.3g})" for h in ex["hull"])
        lines.append(f"  {r['label']}: N = {ex['N']}; true theta vs model hull: "
                     f"{hull}; counters {ex['counters']}")
    return "\n".join(lines)


def _run_task(args: tuple[str, int, str | None, float | None]) -> Any:
    """One scheme of one scenario file: ``(path, scheme index, fidelity, horizon)``."""
    from ..runner import run_scheme

    scn = load_scenario(args[0])
    if args[3] is not None:
        scn.horizon = args[3]
    return run_scheme(scn, scn.schemes[args[1]], args[2])


def _map(fn: Any, tasks: list[Any], jobs: int) -> list[Any]:
    """``fn`` over ``tasks`` in order, in ``jobs`` worker processes (in-process for 1)."""
    if jobs <= 1:
        return [fn(t) for t in tasks]
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        return list(ex.map(fn, tasks))


def _write_json(path: str | None, rows: list[dict[str, Any]]) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(rows, indent=1))


def _run_many(paths: list[str], jobs: int, horizon: float | None = None,
              every_fidelity: bool = False) -> list[tuple[Any, list[Any]]]:
    """Every scheme of every scenario, one task each; with ``every_fidelity`` a plant's
    schemes run at each of its fidelity levels (a plant of one level runs once)."""
    scns = [load_scenario(p) for p in paths]
    for s in scns:
        if horizon is not None:
            s.horizon = horizon
    fids = [tuple(s.spec.fidelities) if every_fidelity and s.spec.fidelities else (None,)
            for s in scns]
    tasks = [(p, i, f, horizon) for p, s, fs in zip(paths, scns, fids) for f in fs
             for i in range(len(s.schemes))]
    results = _map(_run_task, tasks, jobs)
    out, k = [], 0
    for s, fs in zip(scns, fids):
        n = len(s.schemes) * len(fs)
        out.append((s, results[k:k + n]))
        k += n
    return out


def format_mimo_table(rows: list[dict[str, Any]], title: str) -> str:
    """One output's table: a column pair (ours, thesis) per scheme and fidelity."""
    return format_table([{**r, "label": f"{r['label']} [{r['fidelity']}]"} for r in rows], title)


def _emit(done: list[tuple[Any, list[Any]]], args: argparse.Namespace) -> list[dict[str, Any]]:
    """Print each scenario's tables (one per output), plot, and write the JSON rows."""
    from ..runner import rows_for

    all_rows: list[dict[str, Any]] = []
    for scn, runs in done:
        rows = rows_for(scn, runs)
        all_rows.extend(rows)
        if len(scn.outputs) == 1:
            title = (f"Table {scn.table} (case {scn.case}): {scn.title}" if scn.table
                     else scn.title)
            print(format_table(rows, title))
            print()
        else:
            tables = (scn.table or "").split("/")
            for i, out in enumerate(scn.outputs):
                sel = [r for r in rows if r["output"] == out]
                tab = tables[i] if i < len(tables) else scn.table
                title = f"Table {tab} ({out}): {scn.title}" if tab else f"{scn.title} ({out})"
                print(format_mimo_table(sel, title))
                print()
        if args.plots:
            from .plots import plot_runs

            plot_runs(scn, runs, args.plots)
    _write_json(args.json, all_rows)
    return all_rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mmtla-sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run one scenario (file or shipped name)")
    r.add_argument("scenario")
    t = sub.add_parser("tables", help="run the thesis cases and print the tables")
    t.add_argument("--plant", choices=sorted(TABLES), default="siso",
                   help="which thesis tables (siso: Tables 3.1, 3.3, 4.1, 4.3; "
                        "trms: Tables 5.2-5.7; heli: Table 6.2; MIMO ones at thesis and "
                        "lab fidelity)")
    t.add_argument("--horizon", type=float, default=None,
                   help="override every scenario's horizon (s), e.g. for a quick look")
    for p in (r, t):
        p.add_argument("--json", help="write the metric rows to this JSON file")
        p.add_argument("--plots", help="write PNG plots into this directory")
        p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                       help="worker processes (default: 2)")
    sub.add_parser("list", help="list the shipped scenarios")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "list":
            for name, path in sorted(builtin_scenarios().items()):
                print(f"{name:12s} {load_scenario(path).title}")
            return 0
        start = time.perf_counter()
        if args.cmd == "run":
            paths = [str(resolve_scenario(args.scenario))]
            _emit(_run_many(paths, args.jobs), args)
            print(f"[mmtla-sim] {len(paths)} scenario(s) in {time.perf_counter() - start:.1f} s"
                  f" ({args.jobs} worker(s))")
            return 0
        names = TABLES[args.plant]
        paths = [str(resolve_scenario(n)) for n in names]
        done = _run_many(paths, args.jobs, args.horizon, every_fidelity=True)
        _emit(done, args)
        levels = max(len(s.spec.fidelities) for s, _ in done)
        print(f"[mmtla-sim] {len(paths)} {args.plant} scenario(s)"
              + (f" x {levels} fidelity levels" if levels > 1 else "")
              + f" in {time.perf_counter() - start:.1f} s ({args.jobs} worker(s))")
        return 0
    except ScenarioError as exc:
        print(f"mmtla-sim: scenario error: {exc}", file=sys.stderr)
        return 2
    except FloatingPointError as exc:
        print(f"mmtla-sim: run diverged: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
