"""The campaign's rows: running a batch of draws, the Parquet schema, parts and the table.

Every scheme of every run gives one row per output: the ``mmtla-sim`` row (as JSON
in ``row``, less its wall-clock fields, so that rows are reproducible) with its
metrics as columns, the drawn settings (``settings``, JSON), the run's seed, the
true theta and its hull distance to the scheme's initial models (Theorem 3.2's
premise). A scheme that raises gives one row with ``error`` set and no metrics.
Batches are written as Parquet parts atomically (a temporary file renamed), so a
part on disk is always complete; ``runs.parquet`` is the parts combined.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..core.placement import hull_distance
from .draw import Draw, draw_run, scheme_mapping
from .spec import CampaignSpec

__all__ = ["SCALAR_METRICS", "SCHEMA", "read_parts", "run_batch", "write_part", "write_table"]

#: Metric columns (``tc``, a list of convergence times, is its own list column).
SCALAR_METRICS = ("mp", "mu", "ts", "ess", "tv", "ce", "rmse", "ise", "iae")

SCHEMA = pa.schema([
    ("run", pa.int64()), ("seed", pa.int64()), ("cell", pa.int32()), ("base", pa.string()),
    ("fidelity", pa.string()), ("noise_std", pa.float64()), ("placement_type", pa.string()),
    ("placement_n", pa.int64()), ("scheme", pa.string()), ("label", pa.string()),
    ("kind", pa.string()), ("compared", pa.bool_()), ("output", pa.string()),
    ("N", pa.int64()), ("error", pa.string()),
    *[(k, pa.float64()) for k in SCALAR_METRICS], ("tc", pa.list_(pa.float64())),
    ("theta_true", pa.list_(pa.float64())), ("hull_inside", pa.bool_()),
    ("hull_distance", pa.float64()), ("hull_distance_norm", pa.float64()),
    ("settings", pa.string()), ("row", pa.string()), ("wall_time_s", pa.float64()),
])

#: Columns that depend on the machine, not the spec (left out when comparing campaigns).
WALL_CLOCK = ("wall_time_s",)


def _f(v: Any) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else None


def _hull(theta: np.ndarray, models: np.ndarray, lo: np.ndarray, hi: np.ndarray
          ) -> tuple[bool, float, float]:
    hd = hull_distance(theta, models)
    w = np.where(hi > lo, hi - lo, 1.0)
    hn = hull_distance((theta - lo) / w, (models - lo) / w)
    return hd.inside, hd.distance, hn.distance


def _base_row(d: Draw, scheme: str) -> dict[str, Any]:
    c = d.cell
    return {"run": d.run, "seed": d.seed, "cell": None, "base": c.base, "fidelity": c.fidelity,
            "noise_std": c.noise_std, "placement_type": c.placement_type,
            "placement_n": c.placement_n, "scheme": scheme, "label": scheme, "kind": None,
            "compared": scheme == d.compare, "output": None, "N": None, "error": None,
            **{k: None for k in SCALAR_METRICS}, "tc": None, "theta_true": None,
            "hull_inside": None, "hull_distance": None, "hull_distance_norm": None,
            "settings": json.dumps(d.settings, sort_keys=True), "row": None,
            "wall_time_s": None}


def run_draw(d: Draw, cell_index: int) -> list[dict[str, Any]]:
    """The rows of one drawn run: every scheme, every output; a scheme that raises is
    one row naming its error (the campaign goes on)."""
    from .adapter import run_scheme

    rows = []
    for scheme in d.schemes:
        t0 = time.perf_counter()
        try:
            out = run_scheme(scheme_mapping(d, scheme), scheme, d.cell.fidelity,
                             f"campaign run {d.run}")
            inside, dist, dnorm = _hull(out.theta_true, out.models0, out.lower, out.upper)
        except Exception as exc:  # recorded as the run's row
            row = _base_row(d, scheme)
            tb = traceback.extract_tb(exc.__traceback__)
            where = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
            row.update(cell=cell_index, error=f"{type(exc).__name__}: {exc}{where}",
                       wall_time_s=time.perf_counter() - t0)
            rows.append(row)
            continue
        for r in out.rows:
            row = _base_row(d, scheme)
            ex = dict(r.get("extra") or {})
            ex.pop("wall_time_s", None)
            ex.pop("timing_s", None)
            m = r["metrics"]
            tc = m.get("tc")
            row.update(
                cell=cell_index, label=r.get("label", scheme), kind=ex.get("kind"),
                output=r.get("output"), N=int(out.models0.shape[0]),
                **{k: _f(m.get(k)) for k in SCALAR_METRICS},
                tc=None if tc is None else [_f(v) for v in (tc if isinstance(tc, list) else [tc])],
                theta_true=[float(v) for v in out.theta_true], hull_inside=bool(inside),
                hull_distance=float(dist), hull_distance_norm=float(dnorm),
                row=json.dumps({**r, "extra": ex}, sort_keys=True, default=str),
                wall_time_s=out.wall_time_s)
            rows.append(row)
    return rows


def run_batch(spec: CampaignSpec, runs: list[int]) -> list[dict[str, Any]]:
    """The rows of the runs ``runs`` (one Dask task)."""
    rows: list[dict[str, Any]] = []
    for i in runs:
        rows.extend(run_draw(draw_run(spec, i), i // spec.runs))
    return rows


def write_part(directory: Path, rows: list[dict[str, Any]], runs: list[int]) -> Path:
    """Write one batch's rows as ``parts/part-<first run>-<count>.parquet``, atomically."""
    parts = directory / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    path = parts / f"part-{min(runs):07d}-{len(runs):04d}.parquet"
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    pq.write_table(pa.Table.from_pylist(rows, schema=SCHEMA), tmp)
    os.replace(tmp, path)
    return path


def read_parts(directory: Path) -> pa.Table:
    """All complete parts under ``directory/parts`` (leftover temporary files ignored)."""
    files = sorted((directory / "parts").glob("part-*.parquet"))
    if not files:
        return SCHEMA.empty_table()
    return pa.concat_tables([pq.read_table(f, schema=SCHEMA) for f in files])


def write_table(directory: Path) -> pa.Table:
    """Combine the parts into ``runs.parquet`` sorted by run, scheme order and output."""
    t = read_parts(directory)
    if t.num_rows:
        idx = np.lexsort((np.arange(t.num_rows), np.asarray(t["run"])))
        t = t.take(pa.array(idx))
    path = directory / "runs.parquet"
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(t, tmp)
    os.replace(tmp, path)
    return t
