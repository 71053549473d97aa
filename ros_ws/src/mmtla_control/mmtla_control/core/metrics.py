"""Performance specifications of Appendix A.5, with stated definitions.

All sums are over samples taken at a stated rate (``rate_hz``, 100 Hz by
default), as the thesis's formulas are; the time integrals are given beside
them (``*_time`` keys) because sums depend on the rate.

Definitions (tracking error ``e = y_d - y``, ``A = max |y_d|``):

* ``mp`` peak overshoot (%): ``100 max(0, max_t o(t)) / A`` with the signed
  excursion beyond the reference ``o = sign(y_d) (y - y_d)``, taken where
  ``|y_d| >= 0.05 A`` (for a step this is the classic ``(y_max - y_d)/y_d``).
* ``mu`` peak undershoot (%): ``100 max(0, max_t -o(t)) / A`` for tracking
  references; for a step, the wrong-way excursion ``100 max(0, -min sign(y_d) y) / A``.
* ``ts`` settling time (s): the first time after which ``|e| <= band A`` holds
  to the end of the run (band 2 %); ``None`` if it never settles.
* ``ts_edge`` per-edge settling time of a periodic (square) reference, the
  thesis's reading in Tables 5.6, 5.7 and 6.2 (:func:`edge_settling`): for each
  edge ``t_k`` of the command, the time from ``t_k`` after which ``|e| <= band A``
  holds until the next edge; reported as ``{"mean", "max", "edges", "settled"}``
  over the edges, ``mean``/``max`` over the settled ones, ``max`` ``None`` if any
  edge did not settle within its window. ``ts`` is unchanged beside it.
* ``ess`` steady-state error: mean ``|e|`` over the last 10 % of the run.
* ``tc`` parameter convergence time (s), per parameter: the first time after
  which ``|theta_s,i - theta_i| <= band (upper_i - lower_i)`` holds to the end
  (band 2 % of the box width); ``None`` if never.
* ``tv`` total variation ``sum |u(l+1) - u(l)|`` (A.5.3).
* ``ce`` control energy ``||u||_2 = sqrt(sum u^2)``.
* ``rmse`` ``sqrt(mean e^2)`` (A.5.1), ``ise`` ``sum e^2``, ``iae`` ``sum |e|`` (A.5.2).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["METRIC_KEYS", "edge_settling", "recovery", "settling_time", "square_edges",
           "tracking_metrics", "ts_edge"]

METRIC_KEYS = ("mp", "mu", "ts", "ess", "tc", "tv", "ce", "rmse", "ise", "iae", "ts_edge")


def settling_time(t: ArrayLike, err: ArrayLike, tol: float | ArrayLike) -> float | None:
    """First time after which ``|err| <= tol`` holds to the end; ``None`` if never.

    ``err`` may be (K,) or (K, m) (then per column, returning the max of the
    columns is up to the caller). Zero if it always holds.
    """
    tt = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(err, dtype=float))
    outside = e > np.asarray(tol, dtype=float)
    if not outside.any():
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    if last == tt.size - 1:
        return None
    return float(tt[last + 1])


def square_edges(period: float, horizon: float, start: float = 0.0) -> list[float]:
    """Edges of a square command of ``period`` (one every half period from ``start``)."""
    if not (period > 0 and math.isfinite(period)):
        raise ValueError(f"period must be > 0 and finite, got {period!r}")
    half = 0.5 * period
    n = int(math.floor((horizon - start) / half + 1e-9)) + 1
    return [start + k * half for k in range(n) if start + k * half < horizon]


def edge_settling(t: ArrayLike, err: ArrayLike, edges: list[float], tol: float
                  ) -> list[float | None]:
    """Settling time after each edge: within ``[t_k, t_(k+1))`` (the last to the end),
    the time from ``t_k`` after which ``|err| <= tol`` holds to the window's end
    (0 if it never leaves the band, ``None`` if it is outside at the window's last
    sample or the window holds no sample)."""
    tt = np.asarray(t, dtype=float)
    e = np.asarray(err, dtype=float)
    bounds = sorted(float(x) for x in edges) + [math.inf]
    out: list[float | None] = []
    for k in range(len(bounds) - 1):
        w = (tt >= bounds[k]) & (tt < bounds[k + 1])
        if not w.any():
            out.append(None)
            continue
        ts = settling_time(tt[w], e[w], tol)
        out.append(None if ts is None else max(ts - bounds[k], 0.0))
    return out


def ts_edge(t: ArrayLike, err: ArrayLike, edges: list[float], tol: float) -> dict[str, Any]:
    """Summary of :func:`edge_settling`: mean and max over the edges (see module doc)."""
    per = edge_settling(t, err, edges, tol)
    done = [v for v in per if v is not None]
    return {"mean": float(np.mean(done)) if done else None,
            "max": float(max(done)) if done and len(done) == len(per) else None,
            "edges": len(per), "settled": len(done)}


def recovery(t: ArrayLike, err: ArrayLike, events: list[tuple[float, str]], tol: float
             ) -> list[dict[str, Any]]:
    """How the tracking error recovers from each plant fault.

    For each event ``(t_e, what)`` over the window up to the next event (or the end):
    the peak and RMS ``|err|`` and ``recovery_s``, the time after ``t_e`` from which
    ``|err| <= tol`` holds to the end of the window (0 if it never left the band,
    ``None`` if it had not recovered when the window closed).
    """
    tt = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(err, dtype=float))
    out = []
    times = [te for te, _ in events] + [math.inf]
    for i, (te, what) in enumerate(events):
        w = (tt >= te) & (tt < times[i + 1])
        if not w.any():
            out.append({"t": te, "event": what, "peak_error": None, "rms_error": None,
                        "recovery_s": None})
            continue
        ts = settling_time(tt[w], e[w], tol)
        out.append({"t": te, "event": what, "peak_error": float(e[w].max()),
                    "rms_error": float(np.sqrt(np.mean(e[w] ** 2))),
                    "recovery_s": None if ts is None else max(ts - te, 0.0)})
    return out


def tracking_metrics(
    t: ArrayLike,
    y: ArrayLike,
    yd: ArrayLike,
    u: ArrayLike,
    theta_s: ArrayLike | None = None,
    theta_true: ArrayLike | None = None,
    box_width: ArrayLike | None = None,
    band: float = 0.02,
    step: bool = False,
    edges: list[float] | None = None,
) -> dict[str, Any]:
    """Metrics of one output and one input, sampled at the same instants ``t``.

    Returns the keys of :data:`METRIC_KEYS` (``tc`` a list per parameter,
    ``None`` where undefined) plus ``ise_time``, ``iae_time``, ``ce_time`` and
    ``ts_edge`` (:func:`ts_edge` over ``edges``, the command's edges; ``None``
    without edges).
    """
    tt = np.asarray(t, dtype=float)
    yy = np.asarray(y, dtype=float)
    rr = np.asarray(yd, dtype=float)
    uu = np.asarray(u, dtype=float)
    if not (tt.shape == yy.shape == rr.shape == uu.shape) or tt.ndim != 1 or tt.size < 2:
        raise ValueError("t, y, yd and u must be 1-D arrays of the same length >= 2")
    e = rr - yy
    A = float(np.max(np.abs(rr)))
    if A <= 0.0:
        raise ValueError("reference is identically zero: overshoot and bands are undefined")
    sgn = np.sign(rr)
    o = sgn * (yy - rr)
    mask = np.abs(rr) >= 0.05 * A
    mp = 100.0 * max(0.0, float(np.max(o[mask]))) / A
    if step:
        mu = 100.0 * max(0.0, float(-np.min(sgn[-1] * yy))) / A
    else:
        mu = 100.0 * max(0.0, float(np.max(-o[mask]))) / A
    ts = settling_time(tt, e, band * A)
    tail = tt >= tt[0] + 0.9 * (tt[-1] - tt[0])
    ess = float(np.mean(np.abs(e[tail])))
    tc: list[float | None] | None = None
    if theta_s is not None and theta_true is not None and box_width is not None:
        ths = np.atleast_2d(np.asarray(theta_s, dtype=float).T).T
        tht = np.atleast_2d(np.asarray(theta_true, dtype=float).T).T
        wid = np.asarray(box_width, dtype=float).reshape(-1)
        tc = [settling_time(tt, ths[:, i] - tht[:, i], band * wid[i]) for i in range(wid.size)]
    dt = np.diff(tt)
    return {
        "mp": mp,
        "mu": mu,
        "ts": ts,
        "ess": ess,
        "tc": tc,
        "tv": float(np.sum(np.abs(np.diff(uu)))),
        "ce": float(np.sqrt(np.sum(uu * uu))),
        "rmse": float(np.sqrt(np.mean(e * e))),
        "ise": float(np.sum(e * e)),
        "iae": float(np.sum(np.abs(e))),
        "ise_time": float(np.sum(0.5 * (e[1:] ** 2 + e[:-1] ** 2) * dt)),
        "iae_time": float(np.sum(0.5 * (np.abs(e[1:]) + np.abs(e[:-1])) * dt)),
        "ce_time": float(np.sqrt(np.sum(0.5 * (uu[1:] ** 2 + uu[:-1] ** 2) * dt))),
        "ts_edge": None if not edges else ts_edge(tt, e, edges, band * A),
    }
