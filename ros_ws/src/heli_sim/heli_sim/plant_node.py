"""``plant`` node of the simulated 3-DOF helicopter (lockstep or real time).

See ``mmtla_control.nodes.plant_node``.
"""

from __future__ import annotations

from heli_sim import make_plant
from mmtla_control.nodes.plant_node import PlantNode
from mmtla_control.nodes.spin import run

__all__ = ["main"]


def main(args: list[str] | None = None) -> int:
    """Run the plant node until SIGINT / SIGTERM (:func:`mmtla_control.nodes.spin.run`)."""
    return run(lambda: PlantNode(make_plant), args)
