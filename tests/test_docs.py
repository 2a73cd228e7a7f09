"""The documents the code cites exist, and what the code cites in them is there.

Comments and docstrings point at docs/paper.md (equations (1)-(11), steps 1-7, notes 1-10),
docs/api.md and docs/architecture.md; they cite nothing outside the repository and no issue
numbers (docs/architecture.md, Rules of the house).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
CODE_FOLDERS = ("trackplan", "planner", "control", "app", "bench", "tests")


def code_files() -> list[Path]:
    return sorted(p for folder in CODE_FOLDERS for p in (REPO / folder).rglob("*.py")
                  if "__pycache__" not in p.parts)


def test_the_documents_exist() -> None:
    for name in ("README.md", "paper.md", "api.md", "architecture.md"):
        assert (DOCS / name).is_file(), name


def test_paper_keeps_its_numbers() -> None:
    text = (DOCS / "paper.md").read_text(encoding="utf-8")
    for n in range(1, 12):
        if n in (3, 4, 5):
            assert "**(3)-(5)**" in text
        else:
            assert f"**({n})**" in text, f"eq. ({n})"
    notes = text.split("## Where the paper is wrong or vague", 1)[1].split("\n## ", 1)[0]
    assert [int(m) for m in re.findall(r"^(\d+)\. ", notes, flags=re.M)] == list(range(1, 11))
    steps = text.split("## Pipeline, step by step", 1)[1].split("\n## ", 1)[0]
    assert [int(m) for m in re.findall(r"^(\d+)\. ", steps, flags=re.M)] == list(range(1, 8))


def test_code_cites_only_the_projects_documents() -> None:
    outside = re.compile(r"\b(PAPER|API|ARCHITECTURE|STYLE)\.md\b")
    issue = re.compile(r"\bissues? \d+|\(issue \d+", re.I)
    me = Path(__file__).resolve()
    found = []
    for path in code_files():
        if path == me:
            continue
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if outside.search(line) or issue.search(line):
                found.append(f"{path.relative_to(REPO)}:{i}: {line.strip()}")
    if found:
        pytest.fail("cite docs/paper.md, docs/api.md or docs/architecture.md and state the "
                    "reason instead of an issue number:\n" + "\n".join(found))


def test_cited_numbers_exist_in_paper_md() -> None:
    """Every "docs/paper.md, note N" and "docs/paper.md, eq. (N)" names a number that exists."""
    cite = re.compile(r"docs/paper\.md,?\s+(note|eq\.|step)\s*\(?(\d+)\)?")
    limits = {"note": 10, "eq.": 11, "step": 7}
    bad = []
    for path in code_files():
        text = re.sub(r"\s+", " ", path.read_text(encoding="utf-8"))
        for kind, number in cite.findall(text):
            if not 1 <= int(number) <= limits[kind]:
                bad.append(f"{path.relative_to(REPO)}: docs/paper.md {kind} {number}")
    assert not bad, bad


def test_every_problem_type_is_in_the_readme_and_api_md() -> None:
    """Every slug the server can emit (app/errors.py: PROBLEM_TYPES, every ServiceError's
    and every library row's) is named in README.md and in docs/api.md's problem table."""
    from trackplan.app import errors

    slugs = set(errors.PROBLEM_TYPES)
    slugs |= {slug for slug, _ in errors.LIBRARY_PROBLEMS.values()}
    pending = [errors.ServiceError]
    while pending:
        cls = pending.pop()
        slugs.add(cls.slug)
        pending.extend(cls.__subclasses__())
    assert slugs <= set(errors.PROBLEM_TYPES), "a slug without a PROBLEM_TYPES row"
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    api = (DOCS / "api.md").read_text(encoding="utf-8")
    table = api[api.index("### Errors"):api.index("### Limits of one request")]
    for slug in sorted(slugs):
        assert re.search(rf"(?<![\w-]){re.escape(slug)}(?![\w-])", readme), (
            f"README.md does not name the problem type {slug}")
        assert re.search(rf"^\| {re.escape(slug)} \| {errors.PROBLEM_TYPES[slug][0]} \|",
                         table, flags=re.M), f"docs/api.md's Errors table has no row {slug}"
