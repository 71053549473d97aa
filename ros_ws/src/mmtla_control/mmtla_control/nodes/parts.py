"""Scenario parts of a node: the scenario it runs and the core objects of its scheme.

The one place where the nodes meet the scenario loader and the runner's part builder
(``scenario.load_scenario``, ``runner.build_parts``): a change of the scenario schema or
the runner is a change here. The plant's facts (encoder joints, outputs, state indices)
come with the scenario, from its plant's entry in the registry (``scn.spec``).

The loader and the runner (with the core and SciPy behind them: seconds under load)
are imported when a node is built, inside the node's ``main`` (:func:`.spin.run`),
not when its module is: the node's own SIGINT / SIGTERM handling is then in place, so
a stop during those imports ends the node cleanly rather than with a traceback.
"""

from __future__ import annotations

from typing import Any

from ..compile import compile_all
from .params import Param, declare

__all__ = ["SCENARIO_PARAMS", "load_parts", "load_scenario"]


#: Parameters every loop node shares: which scenario and scheme it runs.
SCENARIO_PARAMS = (
    Param("scenario", "trms_step", "MIMO scenario file or shipped name", read_only=True),
    Param("scheme", "mmtla", "scheme of the scenario (mmtla | single)", read_only=True),
)


def load_scenario(name: str) -> Any:
    """The scenario of a file path or a shipped scenario's name."""
    from ..scenario import load_scenario as load
    from ..scenario import resolve_scenario

    return load(resolve_scenario(name))


def load_parts(node: Any) -> tuple[Any, Any]:
    """Declare :data:`SCENARIO_PARAMS` on ``node``; the scenario and the core objects of
    its scheme (``runner.build_parts``), compiled kernels loaded."""
    from ..runner import build_parts

    vals = declare(node, SCENARIO_PARAMS)
    scn = load_scenario(vals["scenario"])
    specs = {s.name: s for s in scn.schemes}
    if vals["scheme"] not in specs:
        raise ValueError(f"parameter scheme: {vals['scheme']!r} is not one of {sorted(specs)}")
    parts = build_parts(scn, specs[vals["scheme"]])
    compile_all((scn.plant,))  # load the compiled kernels now, not at the first step
    return scn, parts
