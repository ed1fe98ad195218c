"""The README and the documentation pages: short README, working relative links, product words only.
(`mkdocs build --strict` in CI checks the site's links and anchors; these checks need no docs extra.)"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# Written by hand; docs/results.md is written by `python -m md3d.eval.results_doc` from a training run.
PAGES = sorted(p for p in (ROOT / "docs").rglob("*.md") if p.name not in ("results.md", "results_notes.md"))
LINK = re.compile(r"\]\(([^)#\s]+)(#[^)\s]*)?\)")
# Words about how the software was made or the machine it was made on belong in the history, not the product.
NOT_PRODUCT = ("../shared", "this session", "previous pass", "earlier pass", "this pass", "load average",
               "engineers", "judged on", "was not run", "tried and not kept")


def test_readme_is_short_and_starts_with_the_two_commands():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 300
    head = "\n".join(lines[:20])
    assert "make demo" in head and "make test" in head


@pytest.mark.parametrize("page", [ROOT / "README.md", *PAGES], ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_at_files(page):
    for target, _ in LINK.findall(page.read_text()):
        if "://" in target or target.startswith("mailto:"):
            continue
        assert (page.parent / target).exists(), f"{page.name}: broken link {target}"


@pytest.mark.parametrize("page", [ROOT / "README.md", *PAGES], ids=lambda p: str(p.relative_to(ROOT)))
def test_pages_speak_of_the_software_only(page):
    text = page.read_text().lower()
    assert [w for w in NOT_PRODUCT if w in text] == []


def test_every_page_is_in_the_site_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    assert [p.relative_to(ROOT / "docs").as_posix() for p in PAGES if p.relative_to(ROOT / "docs").as_posix() not in nav] == []
