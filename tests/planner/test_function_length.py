"""The planner stays in small functions: none in planner/ is longer than MAX_LINES lines
(docstring included), so each stage reads as a few named steps (docs/architecture.md, house
rules)."""

from __future__ import annotations

import ast
from pathlib import Path

PLANNER = Path(__file__).resolve().parents[2] / "planner"
MAX_LINES = 90


def test_no_planner_function_is_longer_than_the_limit():
    long = []
    for path in sorted(PLANNER.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_LINES:
                    long.append(f"{path.relative_to(PLANNER.parent)}:{node.lineno} "
                                f"{node.name} ({lines} lines)")
    assert not long, long
