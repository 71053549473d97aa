"""Probe jump-aware MMTLA on the SISO jump cases and variants of them (not a test).

Runs the thesis-exact MMTLA row, the switching baseline and jump-aware MMTLA of a
shipped SISO scenario, with the scenario's own parameter schedule or with other
jump times and values, and prints RMSE, M_p and the jump-aware counters::

    python scripts/probe_jumps.py case_3_1 case_3_2
    python scripts/probe_jumps.py case_3_1 --variants
    python scripts/probe_jumps.py case_3_1 --no-jump --noise 0.01 --horizon 100
    python scripts/probe_jumps.py case_3_1 --more --from 1   # around the variant it loses
    python scripts/probe_jumps.py case_3_1 --more --oracle   # beside a bank of the true values
    python scripts/probe_jumps.py case_3_1 --no-jump --oracle --start   # the start-up kick

``--oracle`` adds a row that knows the true parameter: the switching baseline's law over
one fixed model per true value of the schedule (the exact value from the start, the new
one within a few samples of each jump), with the scenario's controller gains.
``--known`` adds a row whose controller is handed the true parameter at every period
(jumps included, no identification at all), with the same gains. Where the scenario has
the row ``mmtla_ls_jump`` (jump-aware MMTLA over the least-squares second level), it runs
too (``ls_jump``), and so does ``mmtla_ls_jump_window``, that row with the recovery window
after each detection (``ls_window``; with ``--known`` also the known-theta controller with
the same window at the true jump times, ``known_window``; ``--window SPEED:TIME`` sets
both windows), and where the scenario has them ``mmtla_ls_jump_window_start``, the same
with the window also at the start (``ls_window_start``; ``known_window_start``), and the
baseline with that start-up window, ``cezayirli_start`` (``sw_start``), which the
start rows are also counted against. ``--rows`` keeps only the named rows (the
baseline's always runs). Each jump-aware row starts from its own scenario settings, ``--set``
overrides them in every jump-aware row (``--forgetting`` sets the least-squares rows'
rate), and
``--summary`` counts each row's wins against the baseline and, over drawn schedules, the
jumps each jump-aware row detects; ``--run N --trace T0:T1`` prints the detector's state
(the statistic, the CUSUM, the learned noise std and the second-level error) of the
jump-aware rows every 10 ms of a window::

    python scripts/probe_jumps.py case_3_1 --drawn 20 --known   # the campaign's schedules
    python scripts/probe_jumps.py case_3_2 --drawn 100 --known --summary --forgetting 1
    python scripts/probe_jumps.py case_3_2 --drawn 100 --run 108 --only-jump --trace 11.6:12.4
    python scripts/probe_jumps.py case_3_1 --drawn 100 --known --summary \
        --rows sw_start,ls_window_start,known_window_start
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

import numpy as np

from mmtla_control.core.jump import JumpSettings
from mmtla_control.core.loop import ThetaSchedule
from mmtla_control.core.recovery_window import RecoveryWindow, RecoveryWindowController
from mmtla_control.runner import build_parts, run_scheme
from mmtla_control.scenario import Scenario, load_scenario, resolve_scenario

#: Other jump schedules than the thesis's: (label, initial theta, [(t, value), ...]).
VARIANTS: dict[str, list[tuple[str, list[float], list[tuple[float, list[float]]]]]] = {
    "case_3_1": [
        ("5->-3@6", [5.0], [(6.0, [-3.0])]),
        ("-2->7@3,->-6@11", [-2.0], [(3.0, [7.0]), (11.0, [-6.0])]),
        ("5->2@5", [5.0], [(5.0, [2.0])]),
        ("0->-6.5@7,->3@15", [0.0], [(7.0, [-6.5]), (15.0, [3.0])]),
        ("7->-1@2.5,->6@9.5", [7.0], [(2.5, [-1.0]), (9.5, [6.0])]),
    ],
    "case_3_2": [
        ("->[8,-35]@15", [10.0, -33.0], [(15.0, [8.0, -35.0])]),
        ("->[15.5,-32.5]@6", [10.0, -33.0], [(6.0, [15.5, -32.5])]),
        ("[12,-36]->[7.5,-32.5]@12", [12.0, -36.0], [(12.0, [7.5, -32.5])]),
        ("->[14.5,-36.7]@10,->[9,-34]@25", [10.0, -33.0],
         [(10.0, [14.5, -36.7]), (25.0, [9.0, -34.0])]),
        ("[14,-34]->[11,-36.5]@8", [14.0, -34.0], [(8.0, [11.0, -36.5])]),
    ],
}

#: More schedules of case 3.1 around 5 -> 2 at 5 s, the variant the switching baseline
#: wins on RMSE: other times, other values, the reverse jump, two jumps.
MORE: dict[str, list[tuple[str, list[float], list[tuple[float, list[float]]]]]] = {
    "case_3_1": [
        ("5->2@3", [5.0], [(3.0, [2.0])]),
        ("5->2@8", [5.0], [(8.0, [2.0])]),
        ("5->3.5@5", [5.0], [(5.0, [3.5])]),
        ("5->0.5@5", [5.0], [(5.0, [0.5])]),
        ("2->5@5", [2.0], [(5.0, [5.0])]),
        ("-1->2@5", [-1.0], [(5.0, [2.0])]),
        ("5->2@5,->5@10", [5.0], [(5.0, [2.0]), (10.0, [5.0])]),
        ("5->2@5,->-4@12", [5.0], [(5.0, [2.0]), (12.0, [-4.0])]),
    ],
}


class KnownTheta:
    """A switching selector that always picks the true value: the controller is handed
    ``theta(t)`` at every period (the models are fixed at the schedule's values)."""

    def __init__(self, values: list[tuple[float, ...]], scn: Scenario) -> None:
        self.values = values
        self.N = len(values)
        self.schedule = ThetaSchedule(scn.theta0, scn.theta_changes)
        self.dt = scn.control_period
        self.switch_count = 0
        self.reset()

    def reset(self) -> None:
        self.t = 0.0
        self.current = self._index(0.0)

    def _index(self, t: float) -> int:
        return self.values.index(tuple(float(v) for v in self.schedule(t)))

    def update(self, E: np.ndarray, dt: float) -> None:
        new = self._index(self.t)
        self.switch_count += int(new != self.current)
        self.current = new
        self.t += dt

    @property
    def detection_times(self) -> list[float]:
        """The true jump times up to this period's sample (a recovery window opens at the
        first sample at or after each jump, as at a detection without delay)."""
        return [t for t, _ in self.schedule.changes if t <= self.t - self.dt + 1e-12]


def trace(name: str, scheme: Any, window: tuple[float, float]) -> None:
    """Print the detector's state of the jump-aware ``scheme`` every 10 ms of ``window``
    while it runs: time, ``z``, the CUSUM ``g``, hold-off, learned noise std and ``s = E w``
    per state."""
    det, every = scheme.detector, [0.0]
    update = det.update

    def traced(s: Any, dt: float) -> bool:
        alarm = update(s, dt)
        t = scheme.t - dt  # the time of the sample (decide() has advanced scheme.t)
        if window[0] <= t <= window[1] and t >= every[0] - 1e-9:
            every[0] = t + 0.01
            std = np.array2string(np.sqrt(det.var), precision=4)
            err = np.array2string(np.asarray(s, dtype=float).reshape(-1), precision=4)
            print(f"  {name} t {t:.3f} z {det.z:9.3f} g {det.g:.3f} "
                  f"{'hold ' if det.holding else ''}{'ALARM ' if alarm else ''}"
                  f"std {std} s {err}", flush=True)
        return alarm

    det.update = traced  # type: ignore[method-assign]


def run(scn: Scenario, name: str, jump: dict[str, Any] | None = None,
        oracle: bool = False, known: bool = False,
        window: RecoveryWindow | None = None) -> dict[str, Any]:
    """One row of ``scn``; ``jump``: settings over the row's own ``jump_aware`` ones;
    ``window``: the recovery window (over the row's own, or on the known-theta row)."""
    spec = next((s for s in scn.schemes if s.name == name), None)
    if spec is None:
        raise SystemExit(f"{scn.name}: no scheme {name!r} (it has "
                         f"{', '.join(s.name for s in scn.schemes)})")
    values = sorted({tuple(float(x) for x in scn.theta0),
                     *(tuple(float(x) for x in v) for _, v in scn.theta_changes)})
    if oracle or known:  # the baseline's law, without a window of its own
        spec = dataclasses.replace(spec, name="known" if known else "oracle", models={
            "type": "list", "values": [list(v) for v in values]}, recovery_window=None)
    if jump:  # build_parts validates the merged settings
        spec = dataclasses.replace(spec, jump_aware={**(spec.jump_aware or {}), **jump})
    if window is not None and not known:  # the row's own at_start stays
        at_start = spec.recovery_window is not None and spec.recovery_window.at_start
        spec = dataclasses.replace(spec, recovery_window=dataclasses.replace(
            window, at_start=at_start))
    if name.startswith("mmtla_ls_jump") and FORGETTING[0] is not None:
        spec = dataclasses.replace(spec, weights={**spec.weights, "forgetting": FORGETTING[0]})
    parts = build_parts(scn, spec)
    if known:
        parts.scheme.selector = KnownTheta(values, scn)  # type: ignore[assignment]
        if window is not None:
            parts.controller = RecoveryWindowController(parts.controller, window,
                                                        parts.scheme.selector,
                                                        scn.control_period)
    if TRACE[0] is not None and hasattr(parts.scheme, "detector"):
        trace(name, parts.scheme, TRACE[0])
    r = run_scheme(scn, spec, parts=parts)
    met = r.metrics[scn.outputs[0]]
    res = r.result
    e = res.x[:, 0] - res.yd[:, 0]
    u = np.asarray(res.u).reshape(len(res.t), -1)[:, 0]
    early = (res.t >= 1.0) & (res.t < 5.0)
    th = np.asarray(res.theta_c).reshape(len(res.t), -1)
    moved = np.flatnonzero(np.any(th[1:] != th[0], axis=1))
    first = (f"theta_c {th[0, 0]:g} until {res.t[moved[0] + 1]:g} s " if len(moved)
             else f"theta_c {th[0, 0]:g} throughout ")
    return {"rmse": met["rmse"], "mp": met["mp"], "counters": res.counters,
            "rms_from": float(np.sqrt(np.mean(e[res.t >= FROM[0]] ** 2))),
            "start": first + f"u(0) {u[0]:.1f} e(0.1 s) {e[np.searchsorted(res.t, 0.1)]:.2f} "
                     f"rms[1,5) {np.sqrt(np.mean(e[early] ** 2)):.3f}"}


def drawn(case: str, runs: int, only: list[int] | None = None) -> tuple[
        float | None, list[tuple[str, list[float], list[tuple[float, list[float]]]]]]:
    """The horizon and the schedules of the ``siso_jumps_aware`` campaign at ``--runs
    runs`` for ``case`` (the campaign's own draws: the same runs as ``mmtla-sim campaign
    siso_jumps_aware --runs RUNS``), labelled by their run index; ``only``: these runs."""
    from mmtla_control.campaign.draw import draw_run
    from mmtla_control.campaign.spec import load_spec

    spec = load_spec("siso_jumps_aware", runs)
    out = []
    for i in range(spec.total):
        d = draw_run(spec, i)
        if d.cell.base != case or (only is not None and i not in only):
            continue
        th = d.raw["theta"]
        out.append((f"run {i}", list(th["initial"]),
                    [(c["t"], list(c["value"])) for c in th.get("changes", [])]))
    return spec.horizon, out


#: ``--from``: start of the window of the extra tracking-error RMS column (s).
FROM = [0.0]
#: ``--forgetting``: the forgetting rate of ``mmtla_ls_jump``'s least-squares level (1/s).
FORGETTING: list[float | None] = [None]
#: ``--trace``: the window (s) of the detector trace, or None.
TRACE: list[tuple[float, float] | None] = [None]
#: --rows: the rows to run beside the baseline (None: all)
ROWS: list[set[str] | None] = [None]
ROW_NAMES = ("mmtla", "oracle", "known", "known_window", "known_window_start", "jump",
             "ls_jump", "ls_window", "ls_window_start", "sw_start")


def want(row: str) -> bool:
    """Whether ``--rows`` keeps ``row``."""
    return ROWS[0] is None or row in ROWS[0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+")
    ap.add_argument("--variants", action="store_true", help="run the VARIANTS schedules")
    ap.add_argument("--more", action="store_true", help="run the MORE schedules")
    ap.add_argument("--from", dest="t_from", type=float, default=None,
                    help="also print the tracking-error RMS over t >= this (s)")
    ap.add_argument("--no-jump", action="store_true", help="drop the parameter changes")
    ap.add_argument("--noise", type=float, default=None, help="measurement noise std")
    ap.add_argument("--horizon", type=float, default=None)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a jump_aware setting, over each jump-aware row's own")
    ap.add_argument("--only-jump", action="store_true", help="run only the jump-aware row")
    ap.add_argument("--baseline", default="cezayirli", help="the baseline scheme's name")
    ap.add_argument("--start", action="store_true",
                    help="also print the first theta_c and how long it held, u(0), the "
                         "error at 0.1 s and its RMS over [1, 5) s")
    ap.add_argument("--oracle", action="store_true",
                    help="also run the baseline's law over the true values only")
    ap.add_argument("--known", action="store_true",
                    help="also run a controller handed the true parameter at every period")
    ap.add_argument("--drawn", type=int, default=None, metavar="RUNS",
                    help="the jump schedules of the shipped siso_jumps_aware campaign "
                         "at --runs RUNS (RUNS per case; its seed, draws and horizon)")
    ap.add_argument("--forgetting", type=float, default=None, metavar="RATE",
                    help="the least-squares level's forgetting rate of the mmtla_ls_jump row "
                         "(1/s; default: the scenario's)")
    ap.add_argument("--summary", action="store_true",
                    help="after the runs of each scenario, print how many each row wins "
                         "against the baseline (RMSE, M_p) and, with --known, its RMSE "
                         "over the known-theta controller's (median, p90, max); for the "
                         "jump-aware rows, the jumps detected within 0.5 s, the delays "
                         "and the alarms that detect no jump")
    ap.add_argument("--run", type=int, action="append", default=None, metavar="N",
                    help="with --drawn: only run N of the campaign (repeatable)")
    ap.add_argument("--window", default=None, metavar="SPEED:TIME",
                    help="the recovery window of the ls_window row and of known_window "
                         "(default: the scenario row's)")
    ap.add_argument("--rows", default=None, metavar="ROW,ROW",
                    help=f"run only these rows ({', '.join(ROW_NAMES)}) beside the baseline")
    ap.add_argument("--trace", default=None, metavar="T0:T1",
                    help="print the jump-aware rows' detector state every 10 ms of [T0, T1] s")
    a = ap.parse_args(argv)
    if a.run is not None and a.drawn is None:
        ap.error("--run needs --drawn")
    if a.rows is not None:
        ROWS[0] = {r.strip() for r in a.rows.split(",") if r.strip()}
        unknown = sorted(ROWS[0] - set(ROW_NAMES))
        if unknown:
            ap.error(f"--rows: unknown row {unknown[0]!r}; expected some of "
                     f"{', '.join(ROW_NAMES)}")
    if a.trace is not None:
        try:
            t0, t1 = (float(v) for v in a.trace.split(":"))
        except ValueError:
            ap.error(f"--trace: expected T0:T1 in seconds, got {a.trace!r}")
        if not t0 <= t1:
            ap.error(f"--trace: T0 must not exceed T1, got {a.trace!r}")
        TRACE[0] = (t0, t1)
    window = None
    if a.window is not None:
        try:
            k, tw = (float(v) for v in a.window.split(":"))
            window = RecoveryWindow(k, tw)
        except ValueError as exc:
            ap.error(f"--window: expected SPEED:TIME, SPEED > 1 and TIME > 0 s ({exc})")
    js: dict[str, Any] = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        js[k] = v.lower() == "true" if v.lower() in ("true", "false") else float(v)
    JumpSettings.from_mapping(js)  # a bad --set stops here, naming the key
    if a.t_from is not None:
        FROM[0] = a.t_from
    FORGETTING[0] = a.forgetting
    for name in a.scenarios:
        base = load_scenario(resolve_scenario(name))
        runs: list[dict[str, Any]] = []
        cases = [("thesis", list(base.theta0), [(t, list(v)) for t, v in base.theta_changes])]
        if a.variants:
            cases = VARIANTS.get(base.name, [])
        if a.more:
            cases = MORE.get(base.name, [])
        if a.drawn is not None:
            horizon, cases = drawn(base.name, a.drawn, a.run)
            a.horizon = horizon if a.horizon is None else a.horizon  # the campaign's
            if not cases:
                print(f"{base.name}: no run {a.run} of the campaign is a {base.name} "
                      "run", file=sys.stderr, flush=True)
        jumps: list[list[float]] = []
        for label, th0, changes in cases:
            scn = dataclasses.replace(
                base, theta0=np.asarray(th0, dtype=float),
                theta_changes=[] if a.no_jump else [(t, np.asarray(v, dtype=float))
                                                    for t, v in changes])
            if a.noise is not None:
                scn = dataclasses.replace(scn, noise_std=a.noise)
            if a.horizon is not None:
                scn = dataclasses.replace(scn, horizon=a.horizon)
            if a.seed is not None:
                scn = dataclasses.replace(scn, seed=a.seed)
            out = {}
            if not a.only_jump:
                if want("mmtla"):
                    out["mmtla"] = run(scn, "mmtla")
                out[a.baseline] = run(scn, a.baseline)
            have = {s.name: s for s in scn.schemes}
            if a.oracle and want("oracle"):
                out["oracle"] = run(scn, a.baseline, oracle=True)
            win = have.get("mmtla_ls_jump_window")
            start = have.get("mmtla_ls_jump_window_start")
            if a.known:
                if want("known"):
                    out["known"] = run(scn, a.baseline, known=True)
                if win is not None and want("known_window"):
                    out["known_window"] = run(scn, a.baseline, known=True,
                                              window=window or win.recovery_window)
                if start is not None and want("known_window_start"):
                    out["known_window_start"] = run(
                        scn, a.baseline, known=True, window=dataclasses.replace(
                            window or start.recovery_window, at_start=True))
            det = ""
            if want("jump"):
                out["jump"] = run(scn, "mmtla_jump", js)
                c = out["jump"]["counters"]
                det = (f"  | det {c['detections']} at {c['detection_times']} "
                       f"pruned {c['pruned']} added {c['added']}")
            if "mmtla_ls_jump" in have and want("ls_jump"):
                out["ls_jump"] = run(scn, "mmtla_ls_jump", js)
                c = out["ls_jump"]["counters"]
                det += f"  | ls_jump det {c['detections']} at {c['detection_times']}"
            if win is not None and want("ls_window"):
                out["ls_window"] = run(scn, "mmtla_ls_jump_window", js, window=window)
            if start is not None and want("ls_window_start"):
                out["ls_window_start"] = run(scn, "mmtla_ls_jump_window_start", js,
                                             window=window)
                c = out["ls_window_start"]["counters"]
                det += f"  | ls_window_start det {c['detections']} at {c['detection_times']}"
            if "cezayirli_start" in have and not a.only_jump and want("sw_start"):
                out["sw_start"] = run(scn, "cezayirli_start", window=window)
            print(f"{base.name} {label}: " + "  ".join(
                f"{k} rmse {v['rmse']:.4f} mp {v['mp']:.2f}"
                + (f" rms(t>={a.t_from:g}) {v['rms_from']:.4f}" if a.t_from is not None else "")
                + (f" [{v['start']}]" if a.start else "")
                for k, v in out.items()) + det, flush=True)
            runs.append(out)
            jumps.append([] if a.no_jump else [t for t, _ in changes if t < scn.horizon])
        if a.summary and runs:
            summary(base.name, runs, a.baseline, jumps)
    return 0


def detections(times: list[list[float]], jumps: list[list[float]],
               window: float = 0.5) -> tuple[int, int, list[float], int]:
    """Match detection times to jumps, run by run: a detection within ``window`` s after
    the last jump before it, not matched yet, detects that jump. Returns (detected jumps,
    all jumps, their delays (s), alarms that detect no jump)."""
    found, delays, other = 0, [], 0
    for det, jmp in zip(times, jumps):
        used: set[float] = set()
        jmp = sorted(jmp)
        for t in det:
            before = [j for j in jmp if j <= t + 1e-9]
            if before and t - before[-1] < window and before[-1] not in used:
                used.add(before[-1])
                delays.append(t - before[-1])
            else:
                other += 1
        found += len(used)
    return found, sum(len(j) for j in jumps), delays, other


def summary(case: str, runs: list[dict[str, Any]], baseline: str,
            jumps: list[list[float]]) -> None:
    """Print each row's wins against ``baseline``, its RMSE over the known-theta row's and
    (jump-aware rows) the jumps it detects."""
    for row in runs[0]:
        if "detection_times" in runs[0][row]["counters"]:
            found, total, delays, other = detections(
                [o[row]["counters"]["detection_times"] for o in runs], jumps)
            d = np.asarray(delays) * 1e3
            print(f"{case} {row}: detects {found} of {total} jumps within 0.5 s"
                  + (f" (delay median {np.median(d):.0f} ms, p90 {np.quantile(d, 0.9):.0f} ms)"
                     if len(d) else "")
                  + f"; {other} alarm(s) detect no jump", flush=True)
        if row == baseline or baseline not in runs[0]:
            continue
        r = np.array([o[row]["rmse"] for o in runs])
        m = np.array([o[row]["mp"] for o in runs])
        rb = np.array([o[baseline]["rmse"] for o in runs])
        mb = np.array([o[baseline]["mp"] for o in runs])
        line = (f"{case} {row}: beats {baseline} on RMSE in {int(np.sum(r < rb))}, on M_p in "
                f"{int(np.sum(m < mb))} of {len(runs)}")
        ties = int(np.sum(r == rb)), int(np.sum(m == mb))
        if any(ties):  # mmtla-sim campaign counts a tie as half a win
            line += f" (ties: RMSE {ties[0]}, M_p {ties[1]})"
        if row.endswith("_start") and row != "sw_start" and "sw_start" in runs[0]:
            rs = np.array([o["sw_start"]["rmse"] for o in runs])
            ms = np.array([o["sw_start"]["mp"] for o in runs])
            line += (f"; beats sw_start on RMSE in {int(np.sum(r < rs))}, on M_p in "
                     f"{int(np.sum(m < ms))}")
        # the window rows against the known-theta controller with the same window
        ref = {"ls_window": "known_window", "ls_window_start": "known_window_start"}.get(
            row, "known")
        ref = ref if ref in runs[0] else "known"
        if ref in runs[0] and not row.startswith("known"):
            q = r / np.array([o[ref]["rmse"] for o in runs])
            name = "known-theta" if ref == "known" else "known-theta-with-window"
            line += (f"; RMSE / {name} RMSE median {np.median(q):.3f} p90 "
                     f"{np.quantile(q, 0.9):.3f} max {q.max():.3f}")
        print(line, flush=True)


if __name__ == "__main__":
    sys.exit(main())
