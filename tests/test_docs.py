"""The docs' own links: every relative link in the repository's Markdown files names a file that
exists and, where it names a heading, a heading that file has (GitHub's anchor rule). The
README cites its record in docs/record/ and the record cites the README back, so a section
renamed or moved on one side breaks the other; this finds it."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s]+)\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*)")


def markdown_files() -> list[Path]:
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.md"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return [ROOT / p for p in listed if (ROOT / p).is_file()]


def anchor_of(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    found: set[str] = set()
    seen: dict[str, int] = {}
    fenced = False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        m = None if fenced else HEADING.match(line)
        if m:
            a = anchor_of(m.group(2))
            n = seen.get(a, 0)
            seen[a] = n + 1
            found.add(a if n == 0 else f"{a}-{n}")
    return found


def broken_links(files: list[Path]) -> list[str]:
    cache: dict[Path, set[str]] = {}
    bad = []
    for f in files:
        for m in LINK.finditer(f.read_text()):
            target = m.group(1)
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, rerun+http: ...
                continue
            path, _, anchor = target.partition("#")
            dest = (f.parent / path).resolve() if path else f
            name = f.relative_to(ROOT) if f.is_relative_to(ROOT) else f.name
            if not dest.exists():
                bad.append(f"{name}: {target}: no such file")
                continue
            if anchor and dest.suffix == ".md":
                if dest not in cache:
                    cache[dest] = anchors(dest)
                if anchor not in cache[dest]:
                    bad.append(f"{name}: {target}: no such heading")
    return bad


def test_every_relative_link_in_the_docs_resolves() -> None:
    files = markdown_files()
    assert any(f.name == "README.md" and f.parent == ROOT for f in files)
    assert (ROOT / "docs" / "record" / "detection.md") in files
    assert broken_links(files) == []


def test_the_link_check_finds_a_missing_file_and_a_missing_heading(tmp_path: Path) -> None:
    """The check itself, on pages made for it."""
    (tmp_path / "other.md").write_text("# Layout\n\n```\n# not a heading\n```\n")
    page = tmp_path / "page.md"
    page.write_text(
        "# A heading, with (punctuation)!\n\n"
        "[ok](#a-heading-with-punctuation) [ok too](other.md#layout)\n"
        "[gone](no_such_file.md) [no heading](#nowhere) [web](https://example.org/x)\n"
        "[fenced](other.md#not-a-heading)\n"
    )
    assert broken_links([page]) == [
        "page.md: no_such_file.md: no such file",
        "page.md: #nowhere: no such heading",
        "page.md: other.md#not-a-heading: no such heading",
    ]
