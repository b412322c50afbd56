"""The user docs (README.md, protocol/README.md, docs/**/*.md) carry no internal issue or
session references ("issue 14 item 1", "session 3"): a reader has no access to them."""
from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
INTERNAL = re.compile(r"\bissues?\s+#?\d+|\bsessions?\s+\d+|\bitems?\s+\d+\b", re.I)  # \s: across a line break too


def _docs() -> list[Path]:
    return [REPO / "README.md", REPO / "protocol" / "README.md", *sorted((REPO / "docs").rglob("*.md"))]


def test_no_internal_issue_references_in_the_docs():
    found = []
    for p in _docs():   # the whole text: a reference may break across lines
        text = p.read_text(encoding="utf-8")
        found += [f"{p.relative_to(REPO)}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)!r}"
                  for m in INTERNAL.finditer(text)]
    assert not found, "internal references in user docs: " + "; ".join(found)


def test_the_pattern_finds_what_it_must():
    for text in ("(rod-info: issue 14 item 1)", "Targets of issue 22", "report (session 3,", "kernels (item 1)", "the default until issue\n21"):
        assert INTERNAL.search(text), text
    assert not INTERNAL.search("an issue of 14 grains, item: 3 mm, 3 sessions")


def test_the_readme_is_short_and_in_its_order():
    """At most 250 lines: quick start, the walk-through, metrics and convergence, scenarios in
    brief, outputs, then the links to the docs."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 250, len(text.splitlines())
    heads = [ln for ln in text.splitlines() if ln.startswith("## ")]
    assert heads == ["## Quick start", "## Design a rod", "## Convergence: which numbers are results",
                     "## Scenarios in brief", "## Outputs", "## More"], heads
