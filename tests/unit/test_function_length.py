"""No function in src/ is longer than 60 lines (issue 29: named stages, not long functions),
and no module longer than 500 (docs/architecture.md: a module holds one job).

Ruff's statement and complexity limits (PLR0915, C901 in pyproject.toml) catch most long
functions; lines are what a reader scrolls, so this test counts them: from the ``def`` line
to the last line of the body, docstring excluded (a long Args section is documentation, not
length). Nested functions count inside their parent.
"""

from __future__ import annotations

import ast
from pathlib import Path

MAX_LINES = 60
MAX_MODULE_LINES = 500
SRC = Path(__file__).resolve().parents[2] / "src"


def function_lengths(source: str) -> list[tuple[str, int, int]]:
    """(name, first line, length in lines without the docstring) of every function."""
    rows = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        length = node.end_lineno - node.lineno + 1
        first = node.body[0]
        if (
            isinstance(first, ast.Expr)
            and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)
        ):
            length -= first.end_lineno - first.lineno + 1
        rows.append((node.name, node.lineno, length))
    return rows


def test_the_counter_leaves_docstrings_out_and_counts_code():
    body = "\n".join(f"    x{i} = {i}" for i in range(3))
    source = f'def f():\n    """Doc.\n\n    More.\n    """\n{body}\n'
    assert function_lengths(source) == [("f", 1, 4)]


def test_no_function_in_src_is_longer_than_60_lines():
    long = [
        f"{path.relative_to(SRC)}:{line} {name} ({length} lines)"
        for path in sorted(SRC.rglob("*.py"))
        for name, line, length in function_lengths(path.read_text())
        if length > MAX_LINES
    ]
    assert not long, (
        f"functions over {MAX_LINES} lines (split them into named stages):\n" + "\n".join(long)
    )


def test_no_module_in_src_is_longer_than_500_lines():
    long = [
        f"{path.relative_to(SRC)} ({n} lines)"
        for path in sorted(SRC.rglob("*.py"))
        if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    ]
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by job):\n" + "\n".join(
        long
    )
