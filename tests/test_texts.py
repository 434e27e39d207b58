"""Text rules the tree keeps: no code, doc or UI text names an issue number (a reader of the
code or the docs has no issue tracker; say what the thing is)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREES = ("core", "addon", "docs")
FILES = ("README.md",)
TEXT_SUFFIXES = {".py", ".glsl", ".md", ".json", ".toml", ".txt", ".cfg", ".ini", ".yaml", ".yml"}
ISSUE_NUMBER = re.compile(r"\bissue ?#?[0-9]+", re.IGNORECASE)


def text_files() -> list[Path]:
    found = [ROOT / name for name in FILES]
    for tree in TREES:
        found += [p for p in sorted((ROOT / tree).rglob("*")) if p.suffix in TEXT_SUFFIXES and p.is_file()
                  and "__pycache__" not in p.parts]
    return found


def issue_numbers(text: str) -> list[str]:
    return [match.group(0) for match in ISSUE_NUMBER.finditer(text)]


def test_no_text_names_an_issue_number():
    files = text_files()
    assert any(p.name == "raycast.glsl" for p in files) and any(p.name == "BENCHMARKS.md" for p in files)
    offenders = [f"{p.relative_to(ROOT)}:{n}: {line.strip()[:100]}" for p in files
                 for n, line in enumerate(p.read_text(errors="replace").splitlines(), 1) if issue_numbers(line)]
    assert not offenders, "\n".join(offenders)


def test_the_pattern_finds_issue_numbers():
    assert issue_numbers("## 8. Issue 13: against VTK") == ["Issue 13"]
    assert issue_numbers("see issue #17 and issue17") == ["issue #17", "issue17"]
    assert issue_numbers("the issue's bound, tissue 100 HU") == []
