"""Errors of the campaign subpackage."""

from __future__ import annotations

__all__ = ["CampaignError", "SchedulerUnreachable"]


class CampaignError(ValueError):
    """A campaign spec or output directory that cannot be used (names the key or path)."""


class SchedulerUnreachable(ConnectionError):
    """The Dask scheduler address given did not answer within the timeout."""
