"""Count the lines of config validation code at git revisions (issue 29, item 2).

What counts: every ``__post_init__`` (the checks of the frozen dataclasses), the hand-written
parsers ``from_dict``/``from_plain``, the whole of the shared checking modules
(``validation.py``, ``typecheck.py``, ``pipelines/config.py``; a module missing at a
revision counts 0) and the mapping-to-dataclass converter in ``plain.py`` (``build`` and its
helpers). Two measures: raw lines, and code lines (without docstrings, comments and
blank lines), since the shared modules carry long docstrings.

    python scripts/validation_lines.py b1ffa73 HEAD          # a table; WT: the working tree
    python scripts/validation_lines.py b1ffa73 HEAD --json out.json
"""

from __future__ import annotations

import argparse
import ast
import io
import json
import subprocess
import tokenize
from pathlib import Path

SHARED = (
    "src/graspnet2/validation.py",
    "src/graspnet2/typecheck.py",
    "src/graspnet2/pipelines/config.py",
)
#: functions counted in a module that also holds other code
SHARED_FUNCTIONS = {"src/graspnet2/plain.py": {"build", "_field_value", "_required", "suggest"}}
_RUN: dict = {"capture_output": True, "text": True, "check": True}
METHODS = {"__post_init__": "post_init", "from_dict": "parsers", "from_plain": "parsers"}


def _files(rev: str) -> dict[str, str]:
    """The source files under src/ at ``rev`` (``WT``: the working tree), by path."""
    if rev == "WT":
        names = subprocess.run(["git", "ls-files", "src/"], **_RUN)
        return {n: Path(n).read_text() for n in names.stdout.split() if n.endswith(".py")}
    names = subprocess.run(["git", "ls-tree", "-r", "--name-only", rev, "src/"], **_RUN)
    return {
        n: subprocess.run(["git", "show", f"{rev}:{n}"], **_RUN).stdout
        for n in names.stdout.split()
        if n.endswith(".py")
    }


def _code_lines(source: str) -> set[int]:
    """Line numbers holding code: not blank, not only a comment, not a docstring."""
    tree = ast.parse(source)
    docstrings: set[int] = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef) and body:
            first = body[0]
            value = first.value if isinstance(first, ast.Expr) else None
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                docstrings.update(range(first.lineno, (first.end_lineno or 0) + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT}
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in skip and tok.type != tokenize.ENDMARKER:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return lines - docstrings


def count(rev: str) -> dict[str, dict[str, int]]:
    """``{"raw": {...}, "code": {...}}``: lines per part at ``rev``, and their total."""
    raw = dict.fromkeys(["post_init", "parsers", *SHARED, *SHARED_FUNCTIONS], 0)
    code = dict(raw)
    for name, source in _files(rev).items():
        lines = _code_lines(source)
        if name in SHARED:
            raw[name], code[name] = len(source.splitlines()), len(lines)
            continue
        shared = SHARED_FUNCTIONS.get(name, set())
        for node in ast.walk(ast.parse(source)):
            if not isinstance(node, ast.FunctionDef):
                continue
            part = name if node.name in shared else METHODS.get(node.name)
            if part is not None:
                span = range(node.lineno, (node.end_lineno or node.lineno) + 1)
                raw[part] += len(span)
                code[part] += len(lines.intersection(span))
    return {
        kind: {**parts, "total": sum(parts.values())}
        for kind, parts in (("raw", raw), ("code", code))
    }


def main() -> None:
    """Print the counts of two revisions and how much shorter the second is."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base")
    parser.add_argument("head")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    base, head = count(args.base), count(args.head)
    result = {"base": args.base, "head": args.head, "counts": {"base": base, "head": head}}
    for kind in ("raw", "code"):
        b, h = base[kind]["total"], head[kind]["total"]
        result[f"{kind}_shorter"] = round(1 - h / b, 3)
        print(f"{kind:>4}: {b} -> {h} lines ({100 * (1 - h / b):.1f} % shorter)")
        for part in base[kind]:
            print(f"      {part:<40} {base[kind][part]:>5} -> {head[kind][part]:>5}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
