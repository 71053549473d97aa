"""The accounting of a real-time run: every missed period of the plant by its cause.

In real time (the plant's ``mode: realtime`` and the loop nodes' real-time mode) a
period is *missed* when its command had not reached the plant by the next tick. The
plant counts each one by its cause over the whole run (its ``realtime summary`` log
line and ``/diagnostics``): a command that came after its period (``late_total``), or
one that never came (``cmd_gaps_total``: a gap in the command steps it received, and
``cmd_pending``: the periods after the newest command it received, at the end of the
run). The gaps are split further by the loop nodes' counters on ``/diagnostics``: a
sample the EKF skipped (``skipped``), an estimate the controller skipped (its
``skipped`` less the EKF's), else a command superseded in the plant's keep-last-1
reader or lost. Used by ``mmtla-experiment --mode realtime`` and
``scripts/bench_realtime.py``.
"""

from __future__ import annotations

import re
from typing import Any

__all__ = ["NODE_COUNTERS", "PLANT_TOTALS", "accounting", "accounting_lines",
           "parse_summary"]

#: The whole-run counters of the real-time plant (``PlantNode.realtime_summary``).
PLANT_TOTALS = ("periods_total", "missed_total", "late_samples_total", "late_total",
                "cmd_gaps_total", "cmd_pending")

#: Skip counters of the loop nodes in real-time mode on ``/diagnostics``.
NODE_COUNTERS = ("skipped", "held", "late", "stale", "theta_behind")


def parse_summary(log: str) -> dict[str, str] | None:
    """The key=value pairs of the plant's last ``realtime summary:`` log line, or None."""
    found = re.findall(r"realtime summary: (.*)", log)
    if not found:
        return None
    return dict(kv.split("=", 1) for kv in found[-1].split() if "=" in kv)


def accounting(plant: dict[str, Any], nodes: dict[str, dict[str, Any]]) -> dict[str, int]:
    """Every missed period of a real-time run by cause.

    Parameters
    ----------
    plant : dict
        The plant's whole-run counters (:data:`PLANT_TOTALS`, strings or ints).
    nodes : dict
        Each loop node's newest ``/diagnostics`` values by node name (``ekf``,
        ``controller``, ...).

    Returns
    -------
    dict
        ``periods``, ``missed``, ``late`` (commands after their period), ``never``
        (commands that never came, the pending ones at the end included), of those
        ``ekf_skipped``, ``controller_skipped`` (estimates the controller skipped beyond
        the EKF's), ``superseded_or_lost``; ``unaccounted`` (missed periods neither late
        nor never come: 0 when the counters add up) and ``late_samples`` (samples the
        plant itself sent a period or more late).
    """
    tot = {k: int(plant[k]) for k in PLANT_TOTALS}
    never = tot["cmd_gaps_total"] + tot["cmd_pending"]
    ekf = int(nodes.get("ekf", {}).get("skipped", 0))
    ctl = int(nodes.get("controller", {}).get("skipped", 0))
    return {"periods": tot["periods_total"], "missed": tot["missed_total"],
            "late": tot["late_total"], "never": never, "ekf_skipped": ekf,
            "controller_skipped": ctl - ekf, "superseded_or_lost": never - ctl,
            "unaccounted": tot["missed_total"] - tot["late_total"] - never,
            "late_samples": tot["late_samples_total"]}


def accounting_lines(acc: dict[str, int], nodes: dict[str, dict[str, Any]]) -> list[str]:
    """The accounting (:func:`accounting`) and the nodes' skip counters as text lines."""
    share = 100.0 * acc["missed"] / max(acc["periods"], 1)
    lines = [f"whole run: {acc['missed']} missed of {acc['periods']} periods ({share:.3f} %): "
             f"{acc['late']} commands came late, {acc['never']} never came "
             f"({acc['ekf_skipped']} samples skipped by the EKF, {acc['controller_skipped']} "
             f"estimates by the controller, {acc['superseded_or_lost']} commands superseded "
             f"in the plant's reader or lost); missed periods unaccounted for: "
             f"{acc['unaccounted']}; samples the plant sent a period or more late (its own "
             f"tick late): {acc['late_samples']}"]
    for node in ("ekf", "estimator_bank", "second_level_weights", "controller"):
        got = {k: nodes.get(node, {}).get(k) for k in NODE_COUNTERS if k in nodes.get(node, {})}
        lines.append(f"  {node}: " + (", ".join(f"{k} {v}" for k, v in got.items())
                                      or "(no skip counters)"))
    return lines
