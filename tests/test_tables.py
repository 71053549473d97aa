"""The main job: every SISO thesis table from one run, ours beside the thesis's."""

import json
import math

from mmtla_control.tools.sim_cli import main


def test_tables_print_every_scheme_beside_the_thesis(tmp_path, capsys):
    out = tmp_path / "tables.json"
    assert main(["tables", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for table in ("Table 3.1", "Table 3.3", "Table 4.1", "Table 4.3"):
        assert table in text
    rows = json.loads(out.read_text())
    by_case: dict[str, list[dict]] = {}
    for r in rows:
        by_case.setdefault(r["case"], []).append(r)
    assert sorted(by_case) == ["3.1", "3.2", "4.1", "4.2"]
    for case, rs in by_case.items():
        kinds = {r["extra"]["kind"] for r in rs}
        assert "mmtla" in kinds and kinds & {"switching", "single"}, case
        # the thesis has no least-squares level 2 and no jump-aware MMTLA
        assert all(r["thesis"] is not None for r in rs
                   if r["scheme"] not in ("mmtla_ls", "mmtla_jump", "mmtla_ls_jump",
                                          "mmtla_ls_jump_window",
                                          "mmtla_ls_jump_window_start", "cezayirli_start"))
        for r in rs:
            for k in ("rmse", "ce", "tv", "iae", "ise", "mp"):
                assert math.isfinite(r["metrics"][k]), (case, r["scheme"], k)
            assert r["extra"]["counters"]["non_finite_u"] == 0
