"""Monte Carlo campaigns: many drawn runs of a scenario, on Dask, scored as paired verdicts.

``spec`` loads and validates a campaign spec, ``draw`` turns (spec, run index) into
one run's scenario mapping, ``adapter`` is the one door to the scenario loader and
runner, ``table`` runs batches into Parquet rows, ``execute`` distributes the
batches on Dask (with resume), ``stats`` and ``plots`` give the verdicts
(``summary.md``) and ``cli`` is ``mmtla-sim campaign``. See ``docs/campaigns.md``.
"""

from __future__ import annotations

from .cli import main
from .errors import CampaignError, SchedulerUnreachable
from .execute import CampaignResult, run_campaign
from .spec import CampaignSpec, load_spec, parse_spec, shipped_specs
from .stats import bootstrap_ci, comparisons, summary_markdown

__all__ = [
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "SchedulerUnreachable",
    "bootstrap_ci",
    "comparisons",
    "load_spec",
    "main",
    "parse_spec",
    "run_campaign",
    "shipped_specs",
    "summary_markdown",
]
