"""``plant`` node of the simulated 3-DOF helicopter (lockstep).

See ``mmtla_control.nodes.plant_node``.
"""

from __future__ import annotations

from mmtla_control.nodes.common import run
from mmtla_control.nodes.plant_node import PlantNode


def main(argv: list[str] | None = None) -> int:
    from heli_sim import make_plant

    return run(lambda args: PlantNode(args, make_plant), argv)
