"""tools/longest_functions.py measures what it says, and no function of the tree's Python or C++ sources is over 80 lines."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("longest_functions", ROOT / "tools" / "longest_functions.py")
lf = importlib.util.module_from_spec(spec)
spec.loader.exec_module(lf)

LIMIT = 80


def test_python_functions_count_def_to_last_line_nested_and_methods_too(tmp_path):
    src = "def a():\n    x = 1\n\n    def inner():\n        return 2\n\n    return x\n\n\nclass C:\n    def m(self):\n        pass\n"
    got = {name: (length, line) for length, line, name in lf.python_functions(tmp_path / "x.py", src)}
    assert got == {"a": (7, 1), "a.inner": (2, 4), "C.m": (2, 11)}


def test_cpp_scan_finds_bodies_and_ignores_braces_in_comments_strings_and_control_flow():
    src = (
        "namespace n {\n"  # 1
        "// a } in a comment {\n"  # 2
        "int f(int a) {\n"  # 3
        '  const char* s = "{";\n'  # 4
        "  if (a) {\n"  # 5
        "    return 1;\n"  # 6
        "  }\n"  # 7
        "  return 0;\n"  # 8
        "}\n"  # 9
        "struct S {\n"  # 10
        "  S() : v_(0) {}\n"  # 11
        "  int g() const {\n"  # 12
        "    return v_;\n"  # 13
        "  }\n"  # 14
        "  int v_;\n"  # 15
        "};\n"  # 16
        "}  // namespace n\n"
    )
    got = {name: (length, line) for length, line, name in lf.cpp_functions(src)}
    assert got == {"f": (7, 3), "S": (1, 11), "g": (3, 12)}


SOURCE_DIRS = ("src", "include", "scripts", "bench", "test", "tools")


def tree_sources() -> list[Path]:
    """The Python and C++ files of the source folders, with scripts/' extensionless Python entry points."""
    files = lf.source_files([str(ROOT / d) for d in SOURCE_DIRS], "all")
    scripts = [f for f in sorted((ROOT / "scripts").iterdir()) if f.is_file() and not f.suffix and _is_python_script(f)]
    return files + scripts


def _is_python_script(path: Path) -> bool:
    with path.open("rb") as f:
        return b"python" in f.readline()


def too_long(files: list[Path]) -> list[str]:
    rows = lf.collect([f for f in files if f.suffix], "all")
    for f in files:
        if not f.suffix:  # the tool picks languages by suffix; an extensionless script is Python
            rel = f.relative_to(ROOT)
            rows += [(n, f"{rel}:{line}", name) for n, line, name in lf.python_functions(f, f.read_text())]
    return [f"{where} {name}: {length} lines" for length, where, name in rows if length > LIMIT]


def test_the_scan_covers_every_source_folder_in_both_languages():
    files = tree_sources()
    folders = {f.relative_to(ROOT).parts[0] for f in files}
    assert folders == set(SOURCE_DIRS)
    suffixes = {f.suffix for f in files}
    assert {".py", ".cpp", ".hpp", ""} <= suffixes
    assert ROOT / "bench" / "bench_mppi.cpp" in files and ROOT / "scripts" / "hdif" in files


def test_the_check_finds_a_function_over_the_limit(tmp_path):
    # The limit check itself can fail: one 81-line Python function and one 81-line C++ one.
    py = tmp_path / "long.py"
    py.write_text("def f():\n" + "    x = 1\n" * 79 + "    return x\n")
    cpp = tmp_path / "long.cpp"
    cpp.write_text("int g() {\n" + "  int x = 1;\n" * 79 + "}\n")
    found = too_long([py, cpp])
    assert len(found) == 2 and all("81 lines" in line for line in found), found


def test_no_function_of_the_tree_is_over_80_lines():
    found = too_long(tree_sources())
    assert not found, "split these into named helpers:\n" + "\n".join(found)
