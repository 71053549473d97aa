"""Golden files of the tables' JSON: produce the rows, strip what varies, compare to 1e-9.

The tables are the product. ``tests/golden/*.json`` hold every row that ``mmtla-sim``
writes for the thesis tables and the fault scenario, less the wall-clock figures; a test
reruns them and compares every number to a relative and absolute tolerance of 1e-9 (the
runs are deterministic: the same code gives the same bits; 1e-9 leaves room only for a
reordered floating-point sum, never for a changed result). ``scripts/regen_golden.py``
rewrites them, on purpose only, and prints what changed.

The same bits need the same floating-point kernels, and OpenBLAS and NumPy choose theirs by
CPU at run time: OpenBLAS's Haswell and SkylakeX kernels sum a small matrix product in
different orders, and a row that switches among fixed models (case 3.2, 24 models) follows
the last bit into another switching sequence (390 switches instead of 370, IAE 151 instead
of 161). So the golden files are computed with reference kernels, which every x86-64 CPU
with AVX2 and FMA has (x86-64-v3: Intel since Haswell, AMD since Zen): ``mmtla-sim`` runs
in a child process with OpenBLAS told to use its Haswell kernels and NumPy's dispatch above
x86-64-v3 turned off (:func:`reference_numerics`). Numba's kernels need no such setting:
without fast-math LLVM neither reorders nor fuses floating-point operations, whatever the
CPU it compiles for. docs/results.md, "Figures and the CPU", has the measurements.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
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


#: OpenBLAS's kernels for the golden files (``OPENBLAS_CORETYPE``)
REFERENCE_BLAS_CORE = "Haswell"
#: NumPy's dispatch targets at or below x86-64-v3, the reference (NumPy 2.4's names and the
#: feature names of older releases); any other that the CPU has is turned off
REFERENCE_NUMPY_TARGETS = frozenset({
    "X86_V2", "X86_V3", "SSE", "SSE2", "SSE3", "SSSE3", "SSE41", "POPCNT", "SSE42", "AVX",
    "F16C", "FMA3", "AVX2"})


def reference_numerics() -> dict[str, str] | None:
    """The environment that makes this machine compute with the golden files' kernels.

    ``None`` where it cannot: not x86-64, or no AVX2 and FMA (OpenBLAS's Haswell kernels
    would not run).
    """
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    if not (__cpu_features__.get("AVX2") and __cpu_features__.get("FMA3")):
        return None
    beyond = [f for f in __cpu_dispatch__
              if __cpu_features__.get(f) and f not in REFERENCE_NUMPY_TARGETS]
    env = {"OPENBLAS_CORETYPE": REFERENCE_BLAS_CORE}
    if beyond:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(beyond)
    return env


def no_reference_numerics_reason() -> str:
    return (f"the golden files hold the figures of x86-64-v3 kernels (AVX2, FMA; OpenBLAS "
            f"{REFERENCE_BLAS_CORE}), which this machine ({platform.machine()}) cannot run")


def produce(stem: str, tmp: Path) -> list[dict[str, Any]]:
    """Run ``mmtla-sim`` for one golden file with the reference kernels; its stripped rows."""
    env = reference_numerics()
    if env is None:
        raise RuntimeError(no_reference_numerics_reason())
    out = tmp / f"{stem}.json"
    cmd = [sys.executable, "-m", "mmtla_control.tools.sim_cli", *GOLDEN_RUNS[stem],
           "--json", str(out)]
    done = subprocess.run(cmd, env={**os.environ, **env}, capture_output=True, text=True,
                          check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[2:])} exited with {done.returncode}:\n"
                           f"{done.stderr[-4000:]}")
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
