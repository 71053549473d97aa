"""Rewrite the generated result tables of README.md and docs/*.md from the golden JSON.

The tables are the product, so the documents must not disagree with the code: every table of
figures in the README and in ``docs/results.md`` sits between marker comments::

    <!-- BEGIN generated: results-siso-3.1 -->
    ...
    <!-- END generated -->

and is rewritten from ``tests/golden/*.json`` (the rows ``mmtla-sim`` produces, pinned to 1e-9
by ``tests/test_golden.py``). Numbers are formatted by ``mmtla-sim``'s own formatter, ours beside
the thesis's as ``ours (thesis)``. ``tests/test_docs.py`` fails if running this script would
change a file.

Usage::

    python scripts/gen_docs.py           # rewrite the blocks in place
    python scripts/gen_docs.py --check   # exit 1 and name the files that are out of date
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mmtla_control.tools.sim_cli import _fmt

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "golden"
#: the documents that hold generated blocks
DOCUMENTS = (ROOT / "README.md", ROOT / "docs" / "results.md")

BLOCK = re.compile(r"(<!-- BEGIN generated: (?P<name>[\w.-]+) -->\n)(?P<body>.*?)"
                   r"(<!-- END generated -->)", re.S)

#: metric key -> column heading
HEAD = {"mp": "M_p %", "mu": "M_u %", "ts": "t_s s", "ess": "e_ss", "tc": "t_c s", "tv": "TV",
        "ce": "CE", "rmse": "RMSE", "ise": "ISE", "iae": "IAE"}
SISO_KEYS = ("mp", "mu", "ts", "tc", "tv", "ce", "rmse")
MIMO_KEYS = ("mp", "mu", "ts", "ess", "tv", "ce", "rmse", "ise", "iae")
#: case -> the thesis table it reproduces (SISO)
SISO_CASES = {"case_3_1": "3.1", "case_3_2": "3.3", "case_4_1": "4.1", "case_4_2": "4.3"}
#: scenario -> (pitch table, yaw table)
TRMS_CASES = {"trms_step": ("5.2", "5.3"), "trms_sine": ("5.4", "5.5"),
              "trms_square": ("5.6", "5.7")}


def rows(stem: str) -> list[dict[str, Any]]:
    """The pinned rows of one golden file."""
    return json.loads((GOLDEN / f"{stem}.json").read_text())


def cell(r: dict[str, Any], key: str) -> str:
    """``ours (thesis)``: the thesis's figure only where the row carries one for ``key``."""
    ours = _fmt(r["metrics"].get(key))
    th = r.get("thesis") or {}
    return f"{ours} ({_fmt(th[key])})" if key in th else ours


def table(head: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(b) + " |" for b in body]
    return "\n".join(lines) + "\n"


def siso_table(case: str) -> str:
    sel = [r for r in rows("tables_siso") if r["scenario"] == case]
    return table(["scheme", *(HEAD[k] for k in SISO_KEYS)],
                 [[r["label"], *(cell(r, k) for k in SISO_KEYS)] for r in sel])


def mimo_table(stem: str, scenario: str, output: str) -> str:
    sel = [r for r in rows(stem) if r["scenario"] == scenario and r["output"] == output]
    return table(["scheme", "fidelity", *(HEAD[k] for k in MIMO_KEYS)],
                 [[r["label"], r["fidelity"], *(cell(r, k) for k in MIMO_KEYS)] for r in sel])


def faults_table() -> str:
    body = []
    for r in rows("trms_faults"):
        for ev in r["extra"]["recovery"]:
            rec = ev["recovery_s"]
            body.append([r["label"], r["output"], f"{_fmt(float(ev['t']))} s", ev["event"],
                         _fmt(ev["peak_error"]), _fmt(ev["rms_error"]),
                         "not back" if rec is None else f"{_fmt(rec)} s"])
    head = ["scheme", "output", "t", "event", "peak error rad", "RMS error rad",
            "back in the band"]
    return table(head, body)


def faults_summary() -> str:
    sel = rows("trms_faults")
    return table(["scheme", "output", "RMSE", "e_ss", "CE"],
                 [[r["label"], r["output"], *(_fmt(r["metrics"][k]) for k in ("rmse", "ess", "ce"))]
                  for r in sel])


def siso_summary() -> str:
    """One line per case and scheme (by its name; the labels are in docs/results.md): RMSE
    and M_p, ours (thesis)."""
    body = []
    for case, tab in SISO_CASES.items():
        for r in (r for r in rows("tables_siso") if r["scenario"] == case):
            body.append([f"{tab} ({r['case']})", f"`{r['scheme']}`", cell(r, "rmse"),
                         cell(r, "mp")])
    return table(["table (case)", "scheme", "RMSE", "M_p %"], body)


def mimo_summary(stem: str, cases: dict[str, tuple[str, ...]]) -> str:
    """One line per case and scheme at thesis fidelity: RMSE and M_p per output."""
    sel = [r for r in rows(stem) if r["fidelity"] == "thesis"]
    outputs = list(dict.fromkeys(r["output"] for r in sel))
    head = ["tables", "scheme", *(f"{o} {h}" for o in outputs for h in ("RMSE", "M_p %"))]
    body = []
    for scn, tabs in cases.items():
        for scheme in dict.fromkeys(r["scheme"] for r in sel if r["scenario"] == scn):
            by = {r["output"]: r for r in sel if r["scenario"] == scn and r["scheme"] == scheme}
            first = next(iter(by.values()))
            body.append([f"{'/'.join(tabs)} ({scn})", first["label"],
                         *(cell(by[o], k) for o in outputs for k in ("rmse", "mp"))])
    return table(head, body)


def generators() -> dict[str, Callable[[], str]]:
    """Every block name -> the function that writes its body."""
    gen: dict[str, Callable[[], str]] = {
        "results-siso": siso_summary,
        "results-trms": lambda: mimo_summary("tables_trms", TRMS_CASES),
        "results-heli": lambda: mimo_summary("tables_heli", {"heli_square": ("6.2",)}),
        "results-trms-faults": faults_summary,
        "results-trms-faults-recovery": faults_table,
    }
    for case, tab in SISO_CASES.items():
        gen[f"results-siso-{tab}"] = lambda case=case: siso_table(case)
    for scn, tabs in TRMS_CASES.items():
        for out, tab in zip(("pitch", "yaw"), tabs):
            gen[f"results-trms-{tab}"] = (lambda scn=scn, out=out:
                                          mimo_table("tables_trms", scn, out))
    for out in ("elevation", "travel"):
        gen[f"results-heli-{out}"] = lambda out=out: mimo_table("tables_heli", "heli_square", out)
    return gen


def render(text: str, where: str = "") -> str:
    """``text`` with every generated block rewritten; an unknown block name is an error."""
    gen = generators()

    def one(m: re.Match[str]) -> str:
        name = m["name"]
        if name not in gen:
            raise KeyError(f"{where}: unknown generated block {name!r}; known: {sorted(gen)}")
        return m.group(1) + "\n" + gen[name]() + "\n" + m.group(4)

    return BLOCK.sub(one, text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true",
                    help="change nothing; exit 1 if a document is out of date")
    args = ap.parse_args(argv)
    stale = []
    for doc in DOCUMENTS:
        old = doc.read_text()
        new = render(old, str(doc.relative_to(ROOT)))
        if new != old:
            stale.append(str(doc.relative_to(ROOT)))
            if not args.check:
                doc.write_text(new)
    if args.check and stale:
        print("out of date (run python scripts/gen_docs.py): " + ", ".join(stale))
        return 1
    for s in stale:
        print(f"rewrote {s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
