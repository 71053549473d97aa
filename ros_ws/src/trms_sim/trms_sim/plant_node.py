"""``plant`` node of the simulated TRMS (lockstep or real time).

See ``mmtla_control.nodes.plant_node``.
"""

from __future__ import annotations

from mmtla_control.nodes.plant_node import PlantNode
from mmtla_control.nodes.spin import run
from trms_sim import make_plant

__all__ = ["main"]


def main(args: list[str] | None = None) -> int:
    """Run the plant node until SIGINT / SIGTERM (:func:`mmtla_control.nodes.spin.run`)."""
    return run(lambda: PlantNode(make_plant), args)
