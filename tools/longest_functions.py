#!/usr/bin/env python3
"""Print the N longest functions of the tree, longest first, as ``LINES  file:line  name``.

    python3 tools/longest_functions.py              # the 10 longest, Python and C++
    python3 tools/longest_functions.py -n 20 --lang py src/hdif/experiments

Python functions (and methods, nested ones counted on their own too) are found with ``ast``: a
function's length is from its ``def`` (decorators excluded) to its last line. C++ functions are
found by a brace-matching scan: a ``{`` that follows a ``)`` (optionally ``const``, ``override``,
``noexcept`` or an initializer list) at namespace or class level opens a function body; its length is
from the line of the signature's start to the closing brace. Comments and string literals are
blanked before the scan so braces inside them do not count. It is a measuring aid, not a parser: a
macro that hides braces can fool it.
"""

from __future__ import annotations

import argparse
import ast
import logging
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY_DIRS = ("src", "scripts", "bench", "tools", "test")
CPP_DIRS = ("src", "include")
CPP_SUFFIXES = (".cpp", ".hpp", ".h", ".cc")

log = logging.getLogger("longest_functions")


def python_functions(path: Path, text: str) -> list[tuple[int, int, str]]:
    """(length, first line, qualified name) of every function in one Python source."""
    tree = ast.parse(text, filename=str(path))
    found = []

    def visit(node, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = prefix + child.name
                found.append((child.end_lineno - child.lineno + 1, child.lineno, name))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(tree, "")
    return found


_CPP_LITERAL = re.compile(r'//[^\n]*|/\*.*?\*/|R"([^(]*)\(.*?\)\1"|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', re.S)
# What may stand between a function's closing ')' and its body's '{'.
_CPP_TAIL = re.compile(
    r"\)\s*(?:const\s*|override\s*|final\s*|noexcept\s*|mutable\s*|->\s*[\w:<>,\s*&]+)*(?::[^;{}]*)?$"
)


def _blank(match: re.Match) -> str:
    # Keep the newlines so line numbers stay right; everything else becomes a space.
    return re.sub(r"[^\n]", " ", match.group(0))


def cpp_functions(text: str) -> list[tuple[int, int, str]]:
    """(length, first line, name) of every function body at namespace or class level in C++ text."""
    code = _CPP_LITERAL.sub(_blank, text)
    found = []
    # A stack of the open braces: True for a function body (whose inner braces are not searched).
    stack: list[bool] = []
    body_start = None
    last_stmt_end = 0
    for i, ch in enumerate(code):
        if ch == "{":
            if any(stack):
                stack.append(False)
                continue
            head = code[last_stmt_end:i]
            signature = _function_signature(head)
            stack.append(signature is not None)
            if signature is not None:
                name, offset = signature
                body_start = (code.count("\n", 0, last_stmt_end + offset) + 1, name)
            last_stmt_end = i + 1
        elif ch == "}":
            if not stack:
                continue
            was_function = stack.pop()
            if was_function and body_start is not None:
                first, name = body_start
                found.append((code.count("\n", 0, i) + 1 - first + 1, first, name))
                body_start = None
            if not any(stack):
                last_stmt_end = i + 1
        elif ch == ";" and not any(stack):
            last_stmt_end = i + 1
    return found


def _function_signature(head: str):
    """(name, offset of the signature's first character in head) when head ends a function signature."""
    stripped = head.rstrip()
    if not _CPP_TAIL.search(stripped):
        return None
    # The name stands before the first '(' of the head: the parameter list (an initializer list or a
    # trailing return type comes later).
    m = re.search(r"(operator\s*\(\)|operator\s*[^\s(]+|[~\w:]+(?:<[^()]*>)?)\s*\(", stripped)
    if not m or m.group(1) in ("if", "for", "while", "switch", "catch", "return", "sizeof"):
        return None
    # The signature starts at the head's first character that is not blank or an access label.
    start = len(head) - len(head.lstrip())
    label = re.match(r"\s*(?:(?:public|private|protected)\s*:\s*)+", head)
    if label:
        start = label.end()
    return m.group(1).strip(), start


def collect(paths: list[Path], lang: str) -> list[tuple[int, str, str]]:
    """(length, 'file:line', name) of every function under paths."""
    rows = []
    for path in paths:
        rel = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            log.warning("%s: skipped (%s)", rel, e)
            continue
        if path.suffix in CPP_SUFFIXES and lang in ("cpp", "all"):
            funcs = cpp_functions(text)
        elif path.suffix == ".py" and lang in ("py", "all"):
            try:
                funcs = python_functions(path, text)
            except SyntaxError as e:
                log.warning("%s: skipped (syntax error: %s)", rel, e.msg)
                continue
        else:
            continue
        rows += [(length, f"{rel}:{line}", name) for length, line, name in funcs]
    rows.sort(key=lambda r: (-r[0], r[1]))
    return rows


def source_files(targets: list[str], lang: str) -> list[Path]:
    """The files to scan: the given files and folders, or the tree's source folders."""
    if not targets:
        dirs = {"py": PY_DIRS, "cpp": CPP_DIRS, "all": tuple(dict.fromkeys(PY_DIRS + CPP_DIRS))}[lang]
        targets = [str(ROOT / d) for d in dirs]
    files = []
    for t in targets:
        p = Path(t).resolve()
        if p.is_dir():
            files += sorted(f for f in p.rglob("*") if f.is_file() and f.suffix in (".py",) + CPP_SUFFIXES)
        elif p.is_file():
            files.append(p)
        else:
            raise SystemExit(f"longest_functions: no such file or folder: {t}")
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", help="files or folders (default: the tree's source folders)")
    ap.add_argument("-n", type=int, default=10, help="how many to print (default 10)")
    ap.add_argument("--lang", choices=("py", "cpp", "all"), default="all", help="which sources (default all)")
    a = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    rows = collect(source_files(a.paths, a.lang), a.lang)
    for length, where, name in rows[: a.n]:
        print(f"{length:5d}  {where}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
