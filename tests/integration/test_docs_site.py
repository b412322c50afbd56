"""The docs site builds: `mkdocs build --strict` (mkdocs.yml) exits 0 and writes every page
of its nav; with a broken link or anchor it fails, naming it (validation in mkdocs.yml)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytest.importorskip("mkdocs", reason="mkdocs-material is in the test extra: pip install -e '.[test]'")
pytest.importorskip("material", reason="mkdocs-material is in the test extra: pip install -e '.[test]'")


def _build(root: Path, site: Path) -> subprocess.CompletedProcess:
    """``mkdocs build --strict`` (not ``-q``: it hides the warnings that --strict counts)."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(root / "mkdocs.yml"),
                           "-d", str(site)], cwd=root, env=env, capture_output=True, text=True, timeout=300)


def _nav_pages() -> list[str]:
    """The .md files the nav of mkdocs.yml names."""
    import re

    return re.findall(r"^\s*- [^:]+: (\S+\.md)$", (REPO / "mkdocs.yml").read_text(), re.M)


def test_the_site_builds_strict_with_every_page(tmp_path):
    r = _build(REPO, tmp_path / "site")
    assert r.returncode == 0, r.stderr[-3000:]
    pages = _nav_pages()
    assert "index.md" in pages and "protocol.md" in pages and len(pages) >= 15, pages
    on_disk = {p.name for p in (REPO / "docs").glob("*.md")}
    assert on_disk <= set(pages), on_disk - set(pages)   # every docs page is in the nav
    for page in pages:
        html = tmp_path / "site" / ("index.html" if page == "index.md" else f"{page[:-3]}/index.html")
        assert html.stat().st_size > 5000, page
    home = (tmp_path / "site" / "index.html").read_text()
    assert "Design a rod" in home and 'href="README-running/"' in home   # README.md, its links rewritten


def test_a_broken_anchor_fails_the_build(tmp_path):
    """The same site with one link to a heading that does not exist: exit 1, the link named."""
    root = tmp_path / "repo"
    root.mkdir()
    for name in ("mkdocs.yml", "mkdocs_hooks.py", "README.md"):
        shutil.copy(REPO / name, root / name)
    shutil.copytree(REPO / "protocol", root / "protocol", ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    shutil.copytree(REPO / "docs", root / "docs")
    page = root / "docs" / "README-sweeps.md"
    page.write_text(page.read_text() + "\nSee [the walk-through](../README.md#no-such-heading).\n")
    r = _build(root, tmp_path / "site")
    assert r.returncode == 1 and "no-such-heading" in r.stderr, (r.returncode, r.stderr[-3000:])
