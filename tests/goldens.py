"""Golden files of the tables' JSON: produce the rows, strip what varies, compare to 1e-9.

The tables are the product. ``tests/golden/*.json`` hold every row that ``mmtla-sim``
writes for the thesis tables and the fault scenario, less the wall-clock figures; a test
reruns them and compares every number to a relative and absolute tolerance of 1e-9 (the
runs are deterministic: the same code gives the same bits; 1e-9 leaves room only for a
reordered floating-point sum, never for a changed result). ``scripts/regen_golden.py``
rewrites them, on purpose only, and prints what changed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

GOLDEN_DIR = Path(__file__).parent / "golden"
#: golden file stem -> the ``mmtla-sim`` arguments that produce its rows
GOLDEN_RUNS: dict[str, list[str]] = {
    "tables_siso": ["tables"],
    "tables_trms": ["tables", "--plant", "trms"],
    "tables_heli": ["tables", "--plant", "heli"],
    "trms_faults": ["run", "trms_faults"],
}
#: keys of ``extra`` that measure the machine, not the result
VOLATILE = ("wall_time_s", "timing_s")
RTOL = ATOL = 1e-9


def strip(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without their wall-clock figures."""
    out = []
    for r in rows:
        r = dict(r)
        r["extra"] = {k: v for k, v in (r.get("extra") or {}).items() if k not in VOLATILE}
        out.append(r)
    return out


def produce(stem: str, tmp: Path) -> list[dict[str, Any]]:
    """Run ``mmtla-sim`` for one golden file and return its stripped rows."""
    from mmtla_control.tools.sim_cli import main

    out = tmp / f"{stem}.json"
    assert main([*GOLDEN_RUNS[stem], "--json", str(out)]) == 0
    return strip(json.loads(out.read_text()))


def load(stem: str) -> list[dict[str, Any]]:
    return json.loads((GOLDEN_DIR / f"{stem}.json").read_text())


def differences(got: Any, want: Any, where: str = "") -> list[str]:
    """Every place where ``got`` and ``want`` differ (numbers beyond 1e-9), as text."""
    if isinstance(want, bool) or want is None or isinstance(want, str):
        return [] if got == want else [f"{where}: {got!r} != {want!r}"]
    if isinstance(want, (int, float)):
        if isinstance(got, bool) or not isinstance(got, (int, float)):
            return [f"{where}: {got!r} != {want!r}"]
        if math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL):
            return []
        return [f"{where}: {got!r} != {want!r}"]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{where}: length {len(got) if isinstance(got, list) else got!r} "
                    f"!= {len(want)}"]
        return [d for i, (g, w) in enumerate(zip(got, want))
                for d in differences(g, w, f"{where}[{i}]")]
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(got) != set(want):
            keys = set(got) ^ set(want) if isinstance(got, dict) else "?"
            return [f"{where}: keys differ: {sorted(keys) if keys != '?' else keys}"]
        return [d for k in want for d in differences(got[k], want[k], f"{where}.{k}")]
    raise TypeError(f"{where}: unexpected {type(want).__name__}")


def row_name(r: dict[str, Any]) -> str:
    return "/".join(str(r.get(k)) for k in ("scenario", "scheme", "output", "fidelity")
                    if r.get(k) is not None)
