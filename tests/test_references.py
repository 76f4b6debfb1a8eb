"""Every document the repository's text names is in the repository.

A user has only the repository: a comment, an error message or a page that
points to a file outside it (or to one that is gone) is a dead end.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TEXT = (".py", ".toml", ".md", ".sh", ".txt", ".cfg")
#: a Markdown file name as text names it: ``docs/design.md``, ``findings.md``, ``README.md``
#: files the programs write (outputs, not documents of the repository)
OUTPUTS = {"report.md", "campaign.md", "compare.md"}
MD_NAME = re.compile(r"(?<![\w/.-])((?:\.\.?/)?[\w.-]+(?:/[\w.-]+)*\.md)\b")


def _tracked() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                         check=True).stdout.split()
    return [REPO / f for f in out if f.endswith(TEXT) or f == "Makefile"]


def test_every_named_markdown_file_exists():
    dead = []
    for path in _tracked():
        if path == Path(__file__).resolve():
            continue
        for no, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            for name in MD_NAME.findall(line):
                if name in OUTPUTS:
                    continue
                here = (path.parent / name).resolve()
                candidates = [here, (REPO / name).resolve(), (REPO / "docs" / name).resolve()]
                if not any(c.is_file() and REPO in c.parents for c in candidates):
                    dead.append(f"{path.relative_to(REPO)}:{no}: {name}")
    assert not dead, "names of files that are not in the repository:\n" + "\n".join(dead)


def test_nothing_points_outside_the_repository():
    outside = re.compile(r"\.\./shared|\.\./seed")
    hits = [f"{p.relative_to(REPO)}:{no}" for p in _tracked() if p != Path(__file__).resolve()
            for no, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
            if outside.search(line)]
    assert not hits, hits
