"""The static import closure of Python sources: every ``hdif`` module they can import.

Read with ``ast``, never imported: every ``import`` and ``from ... import`` statement counts,
also those inside functions and behind conditions (a lazy import runs when its function does), and
relative imports are resolved against their package. A module counts with the ``__init__.py`` of
every package above it (importing ``a.b.c`` runs ``a`` and ``a.b`` too). Modules that are not
files under ``src/`` (third-party packages, generated message modules) are not followed.
"""

from __future__ import annotations

import ast
import logging
import xml.etree.ElementTree as ET
from pathlib import Path

log = logging.getLogger(__name__)

PACKAGE = "hdif"


def module_file(src: Path, module: str) -> Path | None:
    """The source file of ``module`` under ``src`` (``a/b.py`` or ``a/b/__init__.py``), or None."""
    base = src.joinpath(*module.split("."))
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def _package_of(src: Path, path: Path) -> str:
    """The package a source file under ``src`` belongs to ('' for a file outside ``src``)."""
    try:
        rel = path.relative_to(src)
    except ValueError:
        return ""
    parts = list(rel.parent.parts)
    return ".".join(parts)


def imported_modules(path: Path, package: str = "") -> set[str]:
    """The absolute names of the modules ``path`` imports anywhere in it (``from a import b`` gives
    ``a`` and ``a.b``: b may be a module). ``package``: the file's package, for relative imports."""
    return imported_names(path.read_bytes(), package, str(path))


def imported_names(source, package: str = "", filename: str = "<source>") -> set[str]:
    """:func:`imported_modules` of Python source text."""
    tree = ast.parse(source, filename=filename)
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".") if package else []
                parent = parent[: len(parent) - (node.level - 1)] if node.level > 1 else parent
                base = ".".join(p for p in (*parent, base) if p)
            if base:
                names.add(base)
            names.update(f"{base}.{alias.name}" if base else alias.name for alias in node.names if alias.name != "*")
    return names


def _with_parents(module: str) -> list[str]:
    parts = module.split(".")
    return [".".join(parts[: i + 1]) for i in range(len(parts))]


def closure(src: Path, entries) -> list[Path]:
    """Every ``hdif`` source file under ``src`` that the files ``entries`` import, directly or
    through each other, the entries themselves included; sorted."""
    src = Path(src)
    seen: set[Path] = set()
    todo = [Path(e) for e in entries]
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        try:
            modules = imported_modules(path, _package_of(src, path))
        except SyntaxError as e:  # still digested as bytes; its imports cannot be read
            log.warning("%s: imports not read (syntax error: %s)", path, e.msg)
            continue
        for module in modules:
            if module.split(".")[0] != PACKAGE:
                continue
            for name in _with_parents(module):
                f = module_file(src, name)
                if f is not None and f not in seen:
                    todo.append(f)
    return sorted(seen)


def launched_scripts(root: Path, package: str = PACKAGE) -> list[Path]:
    """The scripts in ``root/scripts`` that ``root/launch/*.launch`` start as nodes of ``package``."""
    scripts = set()
    for launch in sorted(Path(root).glob("launch/*.launch")):
        try:
            tree = ET.parse(launch)
        except ET.ParseError as e:
            log.warning("%s: not read (%s)", launch, e)
            continue
        for node in tree.iter("node"):
            f = Path(root) / "scripts" / node.get("type", "")
            if node.get("pkg") == package and node.get("type") and f.is_file():
                scripts.add(f)
    return sorted(scripts)
