"""``plant_loop``: the simulated TRMS and its sample-to-command path (the ``plant``,
``ekf`` and ``controller`` nodes) in one process.

See ``mmtla_control.nodes.plant_loop``.
"""

from __future__ import annotations

from mmtla_control.nodes.plant_loop import run_loop
from trms_sim import make_plant

__all__ = ["main"]


def main(args: list[str] | None = None) -> int:
    """Run the three nodes until SIGINT / SIGTERM (:func:`mmtla_control.nodes.spin.run`)."""
    return run_loop(make_plant, args)
