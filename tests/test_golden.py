"""The tables' figures, pinned: every row of every table equals its golden file to 1e-9.

A change that moves a figure fails here and names the row and the metric; if the move is
meant, ``python scripts/regen_golden.py`` rewrites the files and prints what changed, and
the diff of ``tests/golden/`` goes into the commit that changed the figures. The rows are
computed with reference floating-point kernels, the same on every x86-64-v3 machine
(``goldens.reference_numerics``).
"""

import json
import os
import subprocess
import sys

import pytest
from goldens import (
    GOLDEN_RUNS,
    REFERENCE_BLAS_CORE,
    differences,
    load,
    no_reference_numerics_reason,
    produce,
    reference_numerics,
    row_name,
)

#: what a child process reports of its kernels: OpenBLAS's core and NumPy's x86-64-v4 target
PROBE = r"""
import ctypes, json, re
import numpy
from numpy._core._multiarray_umath import __cpu_features__
maps = open("/proc/self/maps").read()
core = None
for lib in sorted(set(re.findall(r"(/\S*lib\S*openblas\S*\.so\S*)", maps))):
    for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename",
                   "openblas_get_corename64_", "openblas_get_corename"):
        f = getattr(ctypes.CDLL(lib), symbol, None)
        if f is not None:
            f.restype = ctypes.c_char_p
            core = f().decode()
            break
    if core is not None:
        break
print(json.dumps({"blas_core": core, "x86_v4": bool(__cpu_features__.get("X86_V4"))}))
"""


def _probe(env: dict[str, str]) -> dict:
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout)


def test_the_reference_kernels_are_in_force_in_the_child():
    """The environment of :func:`goldens.reference_numerics` reaches OpenBLAS and NumPy: a
    child given it runs OpenBLAS's Haswell kernels and no NumPy loop above x86-64-v3, even
    on an AVX-512 machine (where a child without it runs SkylakeX kernels and x86-64-v4
    loops: docs/results.md, "Figures and the CPU")."""
    env = reference_numerics()
    if env is None:
        pytest.skip(no_reference_numerics_reason())
    got = _probe({**os.environ, **env})
    if got["blas_core"] is None:
        pytest.skip("this NumPy is not linked to OpenBLAS: its core cannot be asked (the "
                    "pinned wheels are)")
    assert got == {"blas_core": REFERENCE_BLAS_CORE, "x86_v4": False}
    # the control: the probe reports the targets in force (this process's, without it)
    from numpy._core._multiarray_umath import __cpu_features__

    assert _probe(dict(os.environ))["x86_v4"] == bool(__cpu_features__.get("X86_V4"))


@pytest.mark.parametrize("stem", sorted(GOLDEN_RUNS))
def test_tables_equal_their_golden_file(stem, tmp_path):
    if reference_numerics() is None:
        pytest.skip(no_reference_numerics_reason())
    got, want = produce(stem, tmp_path), load(stem)
    assert [row_name(r) for r in got] == [row_name(r) for r in want]
    diffs = [f"{row_name(w)}{d}" for g, w in zip(got, want) for d in differences(g, w)]
    assert not diffs, f"{len(diffs)} difference(s), first: " + "; ".join(diffs[:10])
