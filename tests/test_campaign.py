"""Campaigns: the same rows on 1 and 2 Dask workers, resume, error rows, bad specs, statistics.

Short horizons (0.5 s of case 3.1) keep the file under two minutes; the Dask
clusters are real LocalClusters of worker processes.
"""

from __future__ import annotations

import logging
import math
import re
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from mmtla_control.campaign import (
    CampaignError,
    SchedulerUnreachable,
    bootstrap_ci,
    comparisons,
    load_spec,
    parse_spec,
    run_campaign,
)
from mmtla_control.campaign.cli import main as campaign_main
from mmtla_control.campaign.draw import draw_run, grid_counts
from mmtla_control.campaign.table import SCHEMA, WALL_CLOCK
from mmtla_control.scenario import resolve_scenario

RUNS = 3


def _base(tmp: Path, name: str, **changes: object) -> Path:
    raw = yaml.safe_load(resolve_scenario("case_3_1").read_text())
    raw.update(name=name, **changes)
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two cells: case 3.1 for 0.5 s (runs fine) and a copy that diverges (every run raises)."""
    tmp = tmp_path_factory.mktemp("spec")
    _base(tmp, "short", horizon=0.5)
    # control period 0.1 s with gains for a 2 ms loop: the sampled loop is unstable and
    # the state overflows at t = 27.2 s (FloatingPointError from the loop)
    raw = yaml.safe_load(resolve_scenario("case_3_1").read_text())
    _base(tmp, "diverging", horizon=40.0, control_period=0.1, control_mode="zoh",
          metrics={"rate_hz": 10.0},
          common={**raw["common"], "controller": {"c": [1000.0, 100.0]}})
    spec = {"name": "test", "seed": 11, "runs": RUNS, "batch_size": 1,
            "base": ["short.yaml", "diverging.yaml"], "schemes": ["mmtla", "cezayirli"],
            "theta": {"draw": "box"},
            "jumps": {"count": [0, 2], "t": [0.1, 0.4], "value": {"draw": "box"}}}
    p = tmp / "test.yaml"
    p.write_text(yaml.safe_dump(spec))
    return p


@pytest.fixture(scope="module")
def cluster2() -> object:
    from distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                     silence_logs=logging.WARNING)
    yield c
    c.close()


@pytest.fixture(scope="module")
def one_worker(spec_path: Path, tmp_path_factory: pytest.TempPathFactory) -> pa.Table:
    out = tmp_path_factory.mktemp("one")
    res = run_campaign(load_spec(spec_path), out, workers=1)
    assert res.ran == 2 * RUNS and not res.failed_batches
    return pq.read_table(out / "runs.parquet")


def _rows(t: pa.Table) -> list[dict]:
    rows = t.drop(list(WALL_CLOCK)).to_pylist()
    for r in rows:  # NaN != NaN: compare convergence times by their repr
        r["tc"] = repr(r["tc"])
    return rows


def test_rows_and_error_rows(one_worker: pa.Table) -> None:
    rows = one_worker.to_pylist()
    assert one_worker.schema.equals(SCHEMA)
    assert sorted({r["run"] for r in rows}) == list(range(2 * RUNS))
    ok = [r for r in rows if r["base"] == "short"]
    bad = [r for r in rows if r["base"] == "diverging"]
    assert len(ok) == RUNS * 2 and all(r["error"] is None for r in ok)
    for r in ok:
        assert r["rmse"] > 0 and math.isfinite(r["rmse"]), r
        assert r["hull_distance"] >= 0 and r["theta_true"] is not None
        s = yaml.safe_load(r["settings"])
        assert s["theta"] == r["theta_true"]
        assert all(0.1 <= j["t"] <= 0.4 for j in s["jumps"])
        assert r["compared"] == (r["scheme"] == "mmtla")
    # case 3.1's box [-7, 8] is MMTLA's hull (models at the ends): every draw inside
    assert all(r["hull_inside"] for r in ok if r["scheme"] == "mmtla")
    # each scheme of each diverging run is one row naming its error; the campaign went on
    assert len(bad) == RUNS * 2
    for r in bad:
        assert r["error"].startswith("FloatingPointError: plant state became non-finite"), r
        assert r["rmse"] is None and r["output"] is None
    # seeds: per run, from the spec seed and the run index only
    spec_seeds = {r["run"]: r["seed"] for r in rows}
    assert len(set(spec_seeds.values())) == 2 * RUNS


def test_two_workers_equal_one(spec_path: Path, cluster2: object, one_worker: pa.Table,
                               tmp_path: Path) -> None:
    res = run_campaign(load_spec(spec_path), tmp_path, scheduler=cluster2.scheduler_address)
    assert _rows(res.table) == _rows(one_worker)
    assert _rows(pq.read_table(tmp_path / "runs.parquet")) == _rows(one_worker)


def test_resume_after_interrupt(spec_path: Path, cluster2: object, one_worker: pa.Table,
                                tmp_path: Path) -> None:
    spec = load_spec(spec_path)
    written: list[list[int]] = []

    def stop_after_two(path: Path, runs: list[int]) -> None:
        written.append(runs)
        if len(written) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, tmp_path, scheduler=cluster2.scheduler_address, on_part=stop_after_two)
    parts = sorted((tmp_path / "parts").glob("part-*.parquet"))
    assert len(parts) == 2 and not (tmp_path / "runs.parquet").exists()
    # a part being written when the process died is a temporary file: ignored
    (tmp_path / "parts" / "part-0000005-0001.tmp999").write_bytes(b"truncated")
    with pytest.raises(CampaignError, match="--resume"):
        run_campaign(spec, tmp_path, workers=0)
    res = run_campaign(spec, tmp_path, workers=0, resume=True)
    assert res.skipped == 2 and res.ran == 2 * RUNS - 2
    runs = res.table["run"].to_pylist()
    assert sorted(set(runs)) == list(range(2 * RUNS))
    assert _rows(res.table) == _rows(one_worker)
    # resuming a finished campaign runs nothing and changes nothing
    again = run_campaign(spec, tmp_path, workers=0, resume=True)
    assert again.ran == 0 and _rows(again.table) == _rows(one_worker)


def test_resume_refuses_another_spec(spec_path: Path, tmp_path: Path) -> None:
    raw = yaml.safe_load(spec_path.read_text())
    raw["base"] = ["short.yaml"]
    raw["runs"] = 1
    run_campaign(parse_spec(raw, "a", spec_path.parent), tmp_path, workers=0)
    raw["seed"] = 12
    with pytest.raises(CampaignError, match="another spec"):
        run_campaign(parse_spec(raw, "b", spec_path.parent), tmp_path, workers=0, resume=True)


def test_unreachable_scheduler_names_address(spec_path: Path, tmp_path: Path) -> None:
    t0 = time.monotonic()
    with pytest.raises(SchedulerUnreachable, match=re.escape("tcp://127.0.0.1:9")):
        run_campaign(load_spec(spec_path), tmp_path, scheduler="tcp://127.0.0.1:9", timeout=2.0)
    assert time.monotonic() - t0 < 30.0


def test_same_draws_whatever_the_order(spec_path: Path) -> None:
    spec = load_spec(spec_path)
    forward = [draw_run(spec, i).settings for i in range(spec.total)]
    backward = [draw_run(spec, i).settings for i in reversed(range(spec.total))][::-1]
    assert forward == backward
    assert forward[0] != forward[1]


@pytest.mark.parametrize(("change", "key"), [
    ({"runz": 3}, "runz: unknown key"),
    ({"runs": 0}, "runs: expected an integer >= 1"),
    ({"fidelity": ["lab"]}, "fidelity: only for the MIMO plants"),
    ({"schemes": ["mmtla", "nope"]}, "schemes: base 'short' has no scheme 'nope'"),
    ({"theta": {"draw": "nominal"}}, "theta.pm_percent: missing"),
    ({"theta": {"draw": "box", "pm": 3}}, "theta.pm: unknown key"),
    ({"jumps": {"count": 1, "t": [0.0, 1.0], "value": {"draw": "box"}}}, "jumps.t: jump times"),
    ({"placement": {"type": ["hexagonal"]}}, "placement.type: expected some of"),
    ({"placement": {"type": "grid"}}, "placement.n: missing"),
    ({"base": "no_such_scenario"}, "base: no_such_scenario: no such file"),
    ({"horizon": 0.5, "noise_std": [-1.0]}, "noise_std: expected a number >= 0"),
])
def test_bad_spec_exit_2_names_key(spec_path: Path, tmp_path: Path, change: dict, key: str,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    raw = yaml.safe_load(spec_path.read_text())
    raw["base"] = ["short.yaml"]
    raw.update(change)
    p = spec_path.parent / f"bad_{abs(hash(key))}.yaml"
    p.write_text(yaml.safe_dump(raw))
    out = tmp_path / "out"
    assert campaign_main([str(p), "--out", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert key in err and str(p) in err, err
    assert not out.exists()


def test_bad_spec_mimo_theta_box(tmp_path: Path) -> None:
    raw = {"name": "x", "seed": 0, "runs": 1, "base": "trms_step", "theta": {"draw": "box"}}
    with pytest.raises(CampaignError, match=re.escape("theta.draw: 'box' draws theta itself")):
        parse_spec(raw, "x.yaml", tmp_path)


def test_drawn_scenario_validated_by_loader(spec_path: Path) -> None:
    raw = yaml.safe_load(spec_path.read_text())
    raw["base"] = ["short.yaml"]
    raw["placement"] = {"type": "list", "n": [2], "schemes": ["cezayirli"]}
    # a switching scheme is fine with 2 models; a 'single' one needs exactly one
    spec = parse_spec(raw, "ok.yaml", spec_path.parent)
    assert [c.placement_n for c in spec.cells] == [2]
    raw2 = {"name": "x", "seed": 0, "runs": 1, "base": "trms_step",
            "placement": {"type": "qmc", "n": 3, "schemes": ["single"]}}
    with pytest.raises(CampaignError, match="single model needs exactly one"):
        parse_spec(raw2, "x.yaml", spec_path.parent)


def test_bootstrap_interval_hand_computed() -> None:
    # x = [1, 1, 1, 0]: a resample's mean is K / 4 with K ~ Binomial(4, 3/4), whose CDF at
    # K = 0..4 is 1/256, 13/256, 67/256, 175/256, 1 (0.0039, 0.051, 0.262, 0.684, 1).
    # 95 %: the 2.5 % quantile is K = 1 (0.0039 < 0.025 < 0.051), the 97.5 % one K = 4.
    assert bootstrap_ci([1, 1, 1, 0], 0.95, 40000, seed=3) == (0.25, 1.0)
    # 50 %: the 25 % quantile is K = 2 (0.051 < 0.25 < 0.262), the 75 % one K = 4 (> 0.684)
    assert bootstrap_ci([1, 1, 1, 0], 0.50, 40000, seed=3) == (0.5, 1.0)
    assert bootstrap_ci([1.0] * 7) == (1.0, 1.0)
    lo, hi = bootstrap_ci([])
    assert math.isnan(lo) and math.isnan(hi)


def test_comparisons_hand_made_table() -> None:
    def row(run: int, scheme: str, rmse: float, mp: float) -> dict:
        return {**{f.name: None for f in SCHEMA}, "run": run, "cell": 0, "base": "b",
                "scheme": scheme, "compared": scheme == "m", "output": "y", "rmse": rmse,
                "ise": rmse * rmse, "mp": mp, "hull_inside": True, "hull_distance_norm": 0.0}

    rows = [row(0, "m", 1.0, 0.0), row(0, "s", 2.0, 0.0),   # win, M_p tie
            row(1, "m", 3.0, 5.0), row(1, "s", 1.5, 10.0),  # loss, M_p win
            row(2, "m", 1.0, 1.0), row(2, "s", 4.0, 2.0),   # win, M_p win
            {**row(3, "m", 0.0, 0.0), "error": "FloatingPointError: x", "rmse": None}]
    (c,) = comparisons(pa.Table.from_pylist(rows, schema=SCHEMA), n_boot=2000)
    assert (c.compared, c.baseline, c.runs, c.failed_compared, c.failed_baseline) == \
        ("m", "s", 4, 1, 0)
    r = c.metrics["rmse"]
    assert r.n == 3 and r.win_rate == pytest.approx(2 / 3) and r.ties == 0
    assert r.ratio_median == pytest.approx(0.5)
    assert r.ratio_p90 == pytest.approx(np.quantile([0.5, 2.0, 0.25], 0.9))
    mp = c.metrics["mp"]
    assert mp.win_rate == pytest.approx((0.5 + 1 + 1) / 3) and mp.ties == 1
    assert mp.ratio_n == 2  # run 0's baseline M_p is 0: no ratio


def test_grid_counts() -> None:
    assert grid_counts(8, 2) == [4, 2]
    assert grid_counts(7, 2) == [7, 1]
    assert grid_counts(64, 2) == [8, 8]
    assert grid_counts(4, 16)[:3] == [2, 2, 1] and math.prod(grid_counts(48, 3)) == 48


def test_shipped_specs_validate() -> None:
    from mmtla_control.campaign import shipped_specs

    names = sorted(shipped_specs())
    assert names == ["heli_theta", "placement", "siso_jumps", "siso_jumps_aware", "trms_theta"]
    for n in names:
        spec = load_spec(n)
        assert spec.total == spec.runs * len(spec.cells) > 0
    trms = load_spec("trms_theta")
    assert [c.fidelity for c in trms.cells] == ["thesis", "lab"]
    small = load_spec("trms_theta", runs=2)  # --runs: the same spec, 2 runs per cell
    assert small.total == 4 and small.digest != trms.digest
    assert draw_run(small, 1).settings == draw_run(trms, 1).settings
    d = draw_run(trms, 0)
    f = d.settings["constants"]
    assert all(0.9 <= v <= 1.1 for v in f.values()) and len(f) > 10
    assert {(c.placement_type, c.placement_n) for c in load_spec("placement").cells} >= \
        {("grid", 64), ("qmc", 2), ("simplex", None)}


def test_mmtla_sim_campaign_command(spec_path: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    from mmtla_control.tools.sim_cli import main as sim_main

    raw = yaml.safe_load(spec_path.read_text())
    raw["base"] = ["short.yaml"]
    p = spec_path.parent / "cli.yaml"
    p.write_text(yaml.safe_dump(raw))
    out = tmp_path / "out"
    assert sim_main(["campaign", str(p), "--out", str(out), "--workers", "0", "--runs", "2"]) == 0
    assert "2 run(s)" in capsys.readouterr().out
    t = pq.read_table(out / "runs.parquet")
    assert sorted(set(t["run"].to_pylist())) == [0, 1] and t.num_rows == 4
    summary = (out / "summary.md").read_text()
    assert "## mmtla vs cezayirli" in summary and "| short |" in summary
    assert sorted(f.name for f in (out / "plots").iterdir()) == [
        "ecdf_short_y_vs_cezayirli.png", "hull_short_y_vs_cezayirli.png"]
    # a second campaign into the same directory without --resume: exit 2, nothing run
    assert sim_main(["campaign", str(p), "--out", str(out), "--workers", "0", "--runs", "2"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert sim_main(["campaign", str(p), "--out", str(tmp_path / "x"), "--scheduler",
                     "tcp://127.0.0.1:9", "--timeout", "1"]) == 1
    assert "tcp://127.0.0.1:9" in capsys.readouterr().err
