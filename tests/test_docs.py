"""The docs stand alone: relative links resolve, and nothing points outside the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: What the project may ship or document; hs_robot/data holds links into firmware_config/ and sim/.
SCANNED = ("hs_robot", "tests", "docs", "firmware_config", "sim", "README.md", "Makefile",
           "pyproject.toml", ".ci")
SUFFIXES = {".py", ".md", ".toml", ".xml", ".cfg", ".txt", ""}
# Built from parts so that this file does not match itself.
OUTSIDE = re.compile("|".join([re.escape("../" + "shared"), re.escape("/work/" + "shared")]))
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _text_files() -> list[Path]:
    files: list[Path] = []
    for name in SCANNED:
        top = ROOT / name
        candidates = [top] if top.is_file() else sorted(top.rglob("*"))
        files += [p for p in candidates if p.is_file() and not p.is_symlink()
                  and p.suffix in SUFFIXES and "__pycache__" not in p.parts
                  and "data" not in p.relative_to(ROOT).parts[1:2]]
    return files


def _markdown() -> list[Path]:
    return [ROOT / "README.md", ROOT / "firmware_config" / "README.md",
            ROOT / "sim" / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def test_no_file_refers_to_files_outside_the_repository() -> None:
    """No source, test, doc or data file names a path outside the repository."""
    offenders = [f"{p.relative_to(ROOT)}:{n}" for p in _text_files()
                 for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
                 if OUTSIDE.search(line)]
    assert offenders == []


@pytest.mark.parametrize("page", _markdown(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_in_the_docs_resolve(page: Path) -> None:
    """Every relative link in the README, docs/ and the data folders' READMEs names a file."""
    broken = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        if not (page.parent / target.split("#")[0]).exists():
            broken.append(target)
    assert broken == []


def test_each_reference_page_cites_an_original_source() -> None:
    """Every page in docs/reference/ links to at least one outside source (a URL or a DOI)."""
    pages = sorted((ROOT / "docs" / "reference").glob("*.md"))
    assert pages
    uncited = [p.name for p in pages if not re.search(r"https?://|doi\.org/",
                                                      p.read_text(encoding="utf-8"))]
    assert uncited == []


def test_the_readme_layout_table_names_every_package_and_top_level_module() -> None:
    """Each subpackage and top-level module of hs_robot has a row in the README's layout table."""
    rows = [line for line in (ROOT / "README.md").read_text().splitlines()
            if line.startswith("| `hs_robot/")]
    named = " ".join(cell for row in rows for cell in re.findall(r"`(hs_robot/[^`]+)`", row))
    pkg = ROOT / "hs_robot"
    parts = [f"hs_robot/{p.name}/" for p in sorted(pkg.iterdir())
             if p.is_dir() and p.name != "__pycache__"]
    parts += [f"hs_robot/{p.name}" for p in sorted(pkg.glob("*.py")) if p.name != "__init__.py"]
    missing = [p for p in parts if p not in named]
    assert not missing, f"not in the README's layout table: {missing}"
