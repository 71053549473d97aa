"""The tables' figures, pinned: every row of every table equals its golden file to 1e-9.

A change that moves a figure fails here and names the row and the metric; if the move is
meant, ``python scripts/regen_golden.py`` rewrites the files and prints what changed, and
the diff of ``tests/golden/`` goes into the commit that changed the figures.
"""

import pytest
from goldens import GOLDEN_RUNS, differences, load, produce, row_name


@pytest.mark.parametrize("stem", sorted(GOLDEN_RUNS))
def test_tables_equal_their_golden_file(stem, tmp_path):
    got, want = produce(stem, tmp_path), load(stem)
    assert [row_name(r) for r in got] == [row_name(r) for r in want]
    diffs = [f"{row_name(w)}{d}" for g, w in zip(got, want) for d in differences(g, w)]
    assert not diffs, f"{len(diffs)} difference(s), first: " + "; ".join(diffs[:10])
