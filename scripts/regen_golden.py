"""Rewrite the golden files of the tables (``tests/golden/*.json``), on purpose only.

Runs every table ``tests/test_golden.py`` checks, prints each row whose figures moved
(beyond 1e-9) and writes the new files. Commit the diff of ``tests/golden/`` with the
change that moved the figures.

    python scripts/regen_golden.py            # all golden files
    python scripts/regen_golden.py tables_heli
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from goldens import GOLDEN_DIR, GOLDEN_RUNS, differences, produce, row_name


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stems", nargs="*", metavar="STEM",
                    help=f"which golden files (default: all of {sorted(GOLDEN_RUNS)})")
    args = ap.parse_args(argv)
    unknown = sorted(set(args.stems) - set(GOLDEN_RUNS))
    if unknown:
        ap.error(f"unknown golden file {unknown[0]!r}; expected one of {sorted(GOLDEN_RUNS)}")
    GOLDEN_DIR.mkdir(exist_ok=True)
    for stem in args.stems or sorted(GOLDEN_RUNS):
        with tempfile.TemporaryDirectory() as tmp:
            rows = produce(stem, Path(tmp))
        path = GOLDEN_DIR / f"{stem}.json"
        if path.exists():
            old = {row_name(r): r for r in json.loads(path.read_text())}
            for r in rows:
                name = row_name(r)
                if name not in old:
                    print(f"{stem}: new row {name}")
                    continue
                for d in differences(r, old.pop(name)):
                    print(f"{stem}: {name}{d} (new != old)")
            for name in old:
                print(f"{stem}: row removed: {name}")
        path.write_text(json.dumps(rows, indent=1, sort_keys=True) + "\n")
        print(f"wrote {path} ({len(rows)} rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
