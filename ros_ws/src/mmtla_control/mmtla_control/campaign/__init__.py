"""Monte Carlo campaigns: many drawn runs of a scenario, on Dask, scored as paired verdicts.

``spec`` loads and validates a campaign spec, ``draw`` turns (spec, run index) into
one run's scenario mapping, ``adapter`` is the one door to the scenario loader and
runner, ``table`` runs batches into Parquet rows, ``execute`` distributes the
batches on Dask (with resume), ``stats`` and ``plots`` give the verdicts
(``summary.md``) and ``cli`` is ``mmtla-sim campaign``. See ``docs/campaigns.md``.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> submodule (imported on first use: ``mmtla-sim`` loads pyarrow and Dask
#: only for its campaign command)
_EXPORTS = {
    "CampaignError": "errors", "SchedulerUnreachable": "errors",
    "CampaignResult": "execute", "run_campaign": "execute",
    "CampaignSpec": "spec", "load_spec": "spec", "parse_spec": "spec", "shipped_specs": "spec",
    "bootstrap_ci": "stats", "comparisons": "stats", "summary_markdown": "stats",
    "main": "cli",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
