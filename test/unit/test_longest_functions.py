"""tools/longest_functions.py measures what it says, and the experiment harness stays within 80 lines a function."""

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


def test_the_experiment_harness_and_the_cli_have_no_function_over_80_lines():
    files = sorted((ROOT / "src" / "hdif" / "experiments").glob("*.py")) + [ROOT / "src" / "hdif" / "cli.py"]
    rows = lf.collect(files, "py")
    too_long = [f"{where} {name}: {length} lines" for length, where, name in rows if length > LIMIT]
    assert not too_long, "split these into named helpers:\n" + "\n".join(too_long)
