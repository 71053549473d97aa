"""The documents: generated tables up to date, the README a guide, no diary, no dead links."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import gen_docs  # noqa: E402

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: the README is a user guide; details belong in docs/ (issue 13: at most 15 KB)
README_MAX_BYTES = 15_000
#: words of a development diary; history belongs in git log
DIARY = re.compile(r"\b(today|yesterday|tonight|this session|this morning|earlier days?|"
                   r"later day|the previous code|not seen since|that was not enough|"
                   r"at the start of the day|of the day)\b", re.I)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def test_generated_blocks_are_up_to_date():
    stale = [str(d.relative_to(ROOT)) for d in gen_docs.DOCUMENTS
             if gen_docs.render(d.read_text(), d.name) != d.read_text()]
    assert not stale, f"out of date, run python scripts/gen_docs.py: {stale}"


def test_every_block_is_used_and_every_golden_row_is_shown():
    text = "".join(d.read_text() for d in gen_docs.DOCUMENTS)
    used = set(re.findall(r"<!-- BEGIN generated: ([\w.-]+) -->", text))
    assert used == set(gen_docs.generators()), set(gen_docs.generators()) ^ used
    results = (ROOT / "docs" / "results.md").read_text()
    for stem in ("tables_siso", "tables_trms", "tables_heli", "trms_faults"):
        for r in gen_docs.rows(stem):
            assert f"| {r['label']} |" in results, (stem, r["label"])
            assert gen_docs.cell(r, "rmse") in results, (stem, r["label"], r["output"])


def test_render_puts_ours_beside_the_thesis():
    row = {"metrics": {"rmse": 0.10733, "mp": None}, "thesis": {"rmse": 0.2091, "mp": 5.16}}
    assert gen_docs.cell(row, "rmse") == "0.1073 (0.2091)"
    assert gen_docs.cell(row, "mp") == "- (5.16)"
    assert gen_docs.cell({"metrics": {"rmse": 1.5}, "thesis": None}, "rmse") == "1.50"


def test_render_refuses_an_unknown_block():
    with pytest.raises(KeyError, match="results-nope"):
        gen_docs.render("<!-- BEGIN generated: results-nope -->\n<!-- END generated -->", "x")


def test_readme_is_a_guide_of_at_most_15_kb():
    size = len((ROOT / "README.md").read_bytes())
    assert size <= README_MAX_BYTES, f"README.md is {size} bytes; move details to docs/"


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: d.name)
def test_no_diary_language(doc):
    hits = [(i, m.group(0)) for i, line in enumerate(doc.read_text().splitlines(), 1)
            for m in DIARY.finditer(line)]
    assert not hits, f"{doc.name}: diary wording at (line, word) {hits}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: d.name)
def test_relative_links_point_to_existing_files_and_headings(doc):
    bad = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r"[a-z]+:", target):
            continue  # http(s), mailto: not checked offline
        path, _, anchor = target.partition("#")
        dest = (doc.parent / path).resolve() if path else doc
        if not dest.exists():
            bad.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(target)
    assert not bad, f"{doc.name}: dead links {bad}"


def _anchors(md: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to dashes."""
    out = set()
    for line in md.read_text().splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return out
