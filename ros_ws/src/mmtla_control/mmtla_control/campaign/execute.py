"""Running a campaign on Dask distributed: batches as tasks, parts as they finish, resume.

By default a ``LocalCluster`` of worker processes (one thread each) on this machine;
``scheduler="tcp://HOST:8786"`` uses a running cluster (``dask scheduler`` on one
host, ``dask worker tcp://HOST:8786`` on each; every worker needs this package
installed). The client writes each finished batch as one Parquet part, so ``resume``
skips exactly the runs already on disk; a run that raises is a row with its error,
a batch whose worker died is retried by the next ``resume``.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from .errors import CampaignError, SchedulerUnreachable
from .spec import CampaignSpec
from .table import read_parts, run_batch, write_part, write_table

__all__ = ["CampaignResult", "batches", "local_cluster", "run_campaign"]

MANIFEST = "campaign.json"


@dataclass
class CampaignResult:
    """What :func:`run_campaign` did: the table and the counts of this invocation."""

    table: pa.Table
    ran: int
    skipped: int
    failed_batches: list[tuple[list[int], str]]


def batches(runs: list[int], size: int) -> list[list[int]]:
    """``runs`` in consecutive chunks of ``size``."""
    return [runs[i:i + size] for i in range(0, len(runs), size)]


def _manifest(spec: CampaignSpec, out: Path, resume: bool) -> None:
    path = out / MANIFEST
    mine = {"name": spec.name, "digest": spec.digest, "runs": spec.total, "seed": spec.seed,
            "batch_size": spec.batch_size, "source": spec.source}
    if path.exists():
        try:
            have = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise CampaignError(f"{path}: unreadable campaign manifest: {exc}") from None
        if not resume:
            raise CampaignError(f"{out}: already holds campaign {have.get('name')!r}; pass "
                                "--resume to continue it or choose another --out")
        if have.get("digest") != spec.digest:
            raise CampaignError(f"{out}: holds campaign {have.get('name')!r} of another spec "
                                f"(digest {have.get('digest')} vs {spec.digest}); --resume "
                                "continues the same spec only")
        return
    if (out / "parts").exists() and any((out / "parts").glob("part-*.parquet")):
        raise CampaignError(f"{out}: holds parts without a {MANIFEST}; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(mine, indent=1))
    os.replace(tmp, path)


#: Worker settings of the campaign's LocalCluster: no statistical profiler and shorter
#: bookkeeping logs (200 one-run tasks grew a worker by 13 MiB with Dask's defaults, by
#: 4 MiB with these; the same batches in one process by 0.3 MiB)
WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                 "distributed.admin.log-length": 1000}


def local_cluster(workers: int) -> Any:
    """A LocalCluster of ``workers`` processes, one thread each, as campaigns use it."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(WORKER_CONFIG):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            dashboard_address=None, silence_logs=logging.ERROR)


def _client(workers: int, scheduler: str | None, timeout: float) -> tuple[Any, Any]:
    """A Dask client (and the LocalCluster it owns, if any)."""
    from distributed import Client

    if scheduler:
        try:
            return Client(scheduler, timeout=timeout), None
        except (OSError, TimeoutError) as exc:
            raise SchedulerUnreachable(f"no Dask scheduler answered at {scheduler} within "
                                       f"{timeout:g} s ({type(exc).__name__})") from None
    cluster = local_cluster(workers)
    try:
        return Client(cluster, timeout=timeout), cluster
    except BaseException:
        cluster.close()
        raise


def _progress(total: int, initial: int) -> Any:
    """A tqdm bar with ETA on a terminal (stderr a TTY), else a silent stand-in."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", desc="campaign",
                disable=not sys.stderr.isatty(), dynamic_ncols=True)


def run_campaign(spec: CampaignSpec, out: str | Path, workers: int = 2,
                 scheduler: str | None = None, resume: bool = False, timeout: float = 10.0,
                 on_part: Callable[[Path, list[int]], None] | None = None) -> CampaignResult:
    """Run every run of ``spec`` not yet in ``out`` and write ``out/runs.parquet``.

    Parameters
    ----------
    spec : CampaignSpec
    out : path
        Output directory (``campaign.json``, ``parts/``, ``runs.parquet``).
    workers : int
        Worker processes of the LocalCluster; 0 runs the batches in this process.
    scheduler : str, optional
        Address of a running Dask scheduler (then ``workers`` is ignored).
    resume : bool
        Continue a campaign already in ``out`` (the same spec): its runs are skipped.
    timeout : float
        Seconds to wait for the scheduler before :class:`SchedulerUnreachable`.
    on_part : callable, optional
        Called as ``on_part(path, runs)`` after each part is written.
    """
    out = Path(out)
    _manifest(spec, out, resume)
    done_table = read_parts(out)
    done = set(done_table["run"].to_pylist())
    todo = [i for i in range(spec.total) if i not in done]
    jobs = batches(todo, spec.batch_size)
    failed: list[tuple[list[int], str]] = []
    bar = _progress(spec.total, len(done))
    try:
        if jobs and workers == 0 and not scheduler:
            for b in jobs:
                path = write_part(out, run_batch(spec, b), b)
                bar.update(len(b))
                if on_part:
                    on_part(path, b)
        elif jobs:
            from distributed import as_completed

            client, cluster = _client(workers, scheduler, timeout)
            try:
                spec_f = client.scatter(spec, broadcast=True)
                futs = {client.submit(run_batch, spec_f, b, pure=False,
                                      key=f"campaign-{spec.digest}-{b[0]}-{len(b)}"): b
                        for b in jobs}
                for fut in as_completed(list(futs)):
                    # drop the client's hold on the result as soon as it is read, so the
                    # worker frees it (holding every future kept every batch's rows in
                    # the workers' memory until the campaign's end)
                    b = futs.pop(fut)
                    try:
                        rows = fut.result()
                    except Exception as exc:  # a lost batch: resume retries it
                        failed.append((b, f"{type(exc).__name__}: {exc}"))
                        continue
                    finally:
                        fut.release()
                    path = write_part(out, rows, b)
                    bar.update(len(b))
                    if on_part:
                        on_part(path, b)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        bar.close()
    table = write_table(out)
    return CampaignResult(table, len(todo) - sum(len(b) for b, _ in failed), len(done), failed)
