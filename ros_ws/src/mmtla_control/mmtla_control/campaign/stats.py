"""Campaign statistics: paired comparisons of MMTLA against each baseline, and summary.md.

A comparison pairs, run by run, the compared (MMTLA) scheme's row with a
baseline's row of the same run and output. On each metric (RMSE, ISE, M_p) the
run is a win (1) if MMTLA's value is smaller, a tie (1/2) if equal, a loss (0)
otherwise; the win rate is the mean over the runs where both schemes have the
metric, with a 95 % percentile bootstrap interval over runs. The ratio is
MMTLA's value over the baseline's (runs with a baseline value > 0). Runs where a
scheme raised are counted as failures of that scheme, not as wins or losses.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

__all__ = ["COMPARED_METRICS", "Comparison", "bootstrap_ci", "comparisons", "summary_markdown"]

#: The metrics compared, with their labels.
COMPARED_METRICS = {"rmse": "RMSE", "ise": "ISE", "mp": "M_p"}
#: Columns of the cell (the sweep's fixed settings) plus the output: a comparison's group.
GROUP = ("base", "fidelity", "noise_std", "placement_type", "placement_n", "output")


def bootstrap_ci(x: Any, level: float = 0.95, n_boot: int = 10000, seed: int = 0,
                 stat: Any = np.mean) -> tuple[float, float]:
    """Percentile bootstrap interval of ``stat(x)`` (resampling the entries of ``x``).

    ``n_boot`` resamples of size ``len(x)`` with replacement, drawn from
    ``default_rng(seed)``; the interval is the ``(1 - level) / 2`` and
    ``(1 + level) / 2`` quantiles of the resampled statistic. NaN for empty ``x``.
    """
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    vals = np.empty(n_boot)
    chunk = max(1, 2_000_000 // a.size)
    for s in range(0, n_boot, chunk):
        k = min(chunk, n_boot - s)
        vals[s:s + k] = stat(a[rng.integers(0, a.size, (k, a.size))], axis=1)
    q = (1.0 - level) / 2.0
    lo, hi = np.quantile(vals, [q, 1.0 - q])
    return float(lo), float(hi)


@dataclass
class MetricComparison:
    """Win rate and ratios on one metric."""

    n: int
    win_rate: float
    ci: tuple[float, float]
    ties: int
    ratio_n: int
    ratio_median: float
    ratio_p90: float
    ratios: list[float] = field(default_factory=list)
    hull: list[float] = field(default_factory=list)
    inside: list[bool] = field(default_factory=list)


@dataclass
class Comparison:
    """MMTLA (``compared``) against one baseline in one group (cell and output)."""

    group: dict[str, Any]
    compared: str
    baseline: str
    runs: int
    failed_compared: int
    failed_baseline: int
    metrics: dict[str, MetricComparison]


def _win(a: float, b: float) -> float:
    return 1.0 if a < b else 0.5 if a == b else 0.0


def comparisons(table: pa.Table, n_boot: int = 10000, seed: int = 0) -> list[Comparison]:
    """Every (group, baseline) comparison of a campaign's table."""
    rows = table.to_pylist()
    by_run: dict[tuple[Any, ...], dict[str, dict[str, Any]]] = defaultdict(dict)
    errors: dict[tuple[Any, ...], dict[str, set[int]]] = defaultdict(lambda: defaultdict(set))
    compared_of: dict[tuple[Any, ...], str] = {}
    schemes_of: dict[tuple[Any, ...], list[str]] = defaultdict(list)
    cell_key = GROUP[:-1]
    outputs: dict[tuple[Any, ...], list[str]] = defaultdict(list)
    for r in rows:
        ck = tuple(r[k] for k in cell_key)
        if r["scheme"] not in schemes_of[ck]:
            schemes_of[ck].append(r["scheme"])
        if r["compared"]:
            compared_of[ck] = r["scheme"]
        if r["error"] is not None:
            errors[ck][r["scheme"]].add(r["run"])
            continue
        if r["output"] not in outputs[ck]:
            outputs[ck].append(r["output"])
        by_run[ck + (r["output"], r["run"])][r["scheme"]] = r
    out = []
    for ck, schemes in schemes_of.items():
        comp = compared_of.get(ck)
        if comp is None:
            continue
        runs_in_cell = {r for key in by_run if key[:-2] == ck for r in [key[-1]]} | \
            {r for s in errors[ck].values() for r in s}
        for o in outputs[ck]:
            keys = sorted(k for k in by_run if k[:-2] == ck and k[-2] == o)
            for b in schemes:
                if b == comp:
                    continue
                mets = {}
                for m in COMPARED_METRICS:
                    wins, ratios, hull, inside = [], [], [], []
                    for k in keys:
                        pair = by_run[k]
                        if comp not in pair or b not in pair:
                            continue
                        a, c = pair[comp][m], pair[b][m]
                        if a is None or c is None:
                            continue
                        wins.append(_win(a, c))
                        if c > 0:
                            ratios.append(a / c)
                            hull.append(pair[comp]["hull_distance_norm"])
                            inside.append(bool(pair[comp]["hull_inside"]))
                    ci = bootstrap_ci(wins, n_boot=n_boot, seed=seed)
                    rr = np.asarray(ratios, dtype=float)
                    mets[m] = MetricComparison(
                        len(wins), float(np.mean(wins)) if wins else float("nan"), ci,
                        sum(1 for w in wins if w == 0.5), len(ratios),
                        float(np.median(rr)) if rr.size else float("nan"),
                        float(np.quantile(rr, 0.9)) if rr.size else float("nan"),
                        ratios, hull, inside)
                out.append(Comparison(dict(zip(GROUP, ck + (o,))), comp, b, len(runs_in_cell),
                                      len(errors[ck].get(comp, ())),
                                      len(errors[ck].get(b, ())), mets))
    return out


def _fmt(v: float) -> str:
    if v != v:
        return "-"
    return f"{v:.3g}"


def _varying(comps: list[Comparison]) -> list[str]:
    return [k for k in GROUP if k == "base" or len({json.dumps(c.group[k]) for c in comps}) > 1
            or (k == "output" and any(c.group[k] not in (None, "y") for c in comps))]


def summary_markdown(spec: Any, table: pa.Table, comps: list[Comparison],
                     plots: list[str] | None = None) -> str:
    """``summary.md``: the campaign, its failures and one table per baseline."""
    rows = table.num_rows
    runs = len(set(table["run"].to_pylist()))
    errs = [e for e in table["error"].to_pylist() if e is not None]
    lines = [f"# Campaign {spec.name}: {spec.title}", "",
             f"{runs} of {spec.total} runs ({len(spec.cells)} cell(s) x {spec.runs}), {rows} rows, "
             f"seed {spec.seed}, spec digest {spec.digest}; {len(errs)} scheme run(s) raised.",
             ""]
    if errs:
        common: dict[str, int] = defaultdict(int)
        for e in errs:
            common[e.split(" (")[0][:120]] += 1
        lines += ["Errors (most frequent first):", ""]
        for e, n in sorted(common.items(), key=lambda kv: -kv[1])[:5]:
            lines.append(f"- {n} x `{e}`")
        lines.append("")
    lines += ["Win rate: share of runs where MMTLA's metric is smaller (ties count 1/2), "
              "[95 % bootstrap interval over runs]; ratio: MMTLA / baseline, median and 90th "
              "percentile; hull: RMSE win rate with the true theta inside / outside the hull "
              "of MMTLA's initial models (Theorem 3.2's premise).", ""]
    var = _varying(comps)
    for b in sorted({c.baseline for c in comps}):
        sel = [c for c in comps if c.baseline == b]
        comp = sel[0].compared
        lines += [f"## {comp} vs {b}", ""]
        head = [k for k in var] + ["n"] + [f"{lab} win" for lab in COMPARED_METRICS.values()] \
            + [f"{lab} ratio med / p90" for lab in COMPARED_METRICS.values()] \
            + ["hull in / out (RMSE win)", "failed (MMTLA / base)"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for c in sel:
            cells = ["-" if c.group[k] is None else str(c.group[k]) for k in var]
            cells.append(str(c.metrics["rmse"].n))
            for m in COMPARED_METRICS:
                mc = c.metrics[m]
                cells.append(f"{_fmt(mc.win_rate)} [{_fmt(mc.ci[0])}, {_fmt(mc.ci[1])}]")
            for m in COMPARED_METRICS:
                mc = c.metrics[m]
                cells.append(f"{_fmt(mc.ratio_median)} / {_fmt(mc.ratio_p90)}")
            mc = c.metrics["rmse"]
            ins = [r < 1.0 for r, i in zip(mc.ratios, mc.inside) if i]
            outs = [r < 1.0 for r, i in zip(mc.ratios, mc.inside) if not i]
            cells.append(f"{_fmt(float(np.mean(ins))) if ins else '-'} ({len(ins)}) / "
                         f"{_fmt(float(np.mean(outs))) if outs else '-'} ({len(outs)})")
            cells.append(f"{c.failed_compared} / {c.failed_baseline}")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if plots:
        lines += ["Plots: " + ", ".join(f"[{p}]({p})" for p in plots), ""]
    return "\n".join(lines)
