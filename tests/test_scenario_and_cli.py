import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from mmtla_control.core.metrics import METRIC_KEYS
from mmtla_control.runner import run_scenario
from mmtla_control.scenario import ScenarioError, builtin_scenarios, load_scenario
from mmtla_control.tools.sim_cli import SISO_TABLES, main

SHIPPED = builtin_scenarios()


def test_every_thesis_case_ships_and_validates():
    for name in SISO_TABLES:
        scn = load_scenario(SHIPPED[name])
        assert scn.thesis, name
        assert len(scn.schemes) >= 2


def _write(tmp_path, mutate):
    raw = yaml.safe_load(Path(SHIPPED["case_3_1"]).read_text())
    mutate(raw)
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.mark.parametrize("mutate,match", [
    (lambda r: r.update(horizn=3.0), r"top level: unknown key 'horizn'"),
    (lambda r: r["common"].update(gain=1.0), r"common: unknown key 'gain'"),
    (lambda r: r["box"].update(lower=[9.0]), r"box: lower\[0\] = 9.0 > upper\[0\] = 8.0"),
    (lambda r: r.pop("horizon"), r"missing required key 'horizon'"),
    (lambda r: r["schemes"][0].update(kind="magic"), r"schemes\[0\].kind: expected one of"),
    (lambda r: r.update(control_period=-1), r"control_period: expected a positive number"),
    (lambda r: r["theta"].update(initial=[99.0]), r"outside the box"),
    (lambda r: r["plant"].update(model="rocket"), r"unknown plant 'rocket'"),
    (lambda r: r["schemes"][0]["weights"].update(method="fast"), None),
])
def test_schema_errors_name_file_and_key(tmp_path, mutate, match):
    p = _write(tmp_path, mutate)
    if match is None:  # caught when the scheme is built
        scn = load_scenario(p)
        with pytest.raises(ScenarioError, match="unknown weight method"):
            run_scenario(scn)
        return
    with pytest.raises(ScenarioError, match=match) as info:
        load_scenario(p)
    assert str(p) in str(info.value)


def _short(tmp_path, horizon=1.0, seed=0, noise=0.0):
    def mutate(r):
        r.update(horizon=horizon, seed=seed, noise_std=noise, control_mode="zoh")
    return _write(tmp_path, mutate)


def test_run_writes_rows_and_plots(tmp_path):
    p = _short(tmp_path)
    out = tmp_path / "rows.json"
    assert main(["run", str(p), "--json", str(out), "--plots", str(tmp_path / "plots"),
                 "--jobs", "1"]) == 0
    rows = json.loads(out.read_text())
    assert [r["scheme"] for r in rows] == ["mmtla", "mmtla_ls", "cezayirli", "mmtla_jump",
                                          "mmtla_ls_jump", "mmtla_ls_jump_window",
                                          "mmtla_ls_jump_window_start", "cezayirli_start"]
    for r in rows:
        assert set(r) >= {"table", "case", "scheme", "output", "metrics", "thesis"}
        assert set(r["metrics"]) == set(METRIC_KEYS)
    assert rows[0]["thesis"]["mp"] == 5.16
    pngs = sorted(f.name for f in (tmp_path / "plots").glob("*.png"))
    assert pngs == ["case_3_1_input.png", "case_3_1_parameters.png", "case_3_1_tracking.png",
                    "case_3_1_weights.png"]


def test_seeded_noisy_runs_are_identical(tmp_path):
    scn = load_scenario(_short(tmp_path, horizon=0.5, seed=7, noise=1e-3))
    a = run_scenario(scn)
    b = run_scenario(scn)
    for ra, rb in zip(a, b):
        np.testing.assert_array_equal(ra.result.x, rb.result.x)
        np.testing.assert_array_equal(ra.result.u, rb.result.u)
    scn.seed = 8
    c = run_scenario(scn)
    assert not np.array_equal(a[0].result.u, c[0].result.u)


def test_cli_reports_schema_error_with_exit_code_2(tmp_path):
    p = _write(tmp_path, lambda r: r.update(bogus=1))
    proc = subprocess.run([sys.executable, "-m", "mmtla_control.tools.sim_cli", "run", str(p)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "unknown key 'bogus'" in proc.stderr
