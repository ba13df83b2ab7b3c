#!/usr/bin/env bash
# Runs every test: gtest + rostest through catkin (`catkin_make run_tests`), pytest on the Python
# core and glue, then sums all JUnit results with catkin_test_results. Exits non-zero on any failure.
#   --pytest-only   only pytest (works before a catkin build for the ROS-free core)
#   extra args      passed to pytest (e.g. -k mapping)
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck disable=SC1091
source "$root/tools/env.sh"
pytest_only=0
if [ "${1:-}" = "--pytest-only" ]; then pytest_only=1; shift; fi
results="$WS/build/test_results"
rc=0

if [ $pytest_only -eq 0 ]; then
  echo "[hdif] gtest + rostest (catkin_make run_tests)"
  # run_tests first: it clears build/test_results, where pytest's report goes afterwards.
  (cd "$WS" && catkin_make run_tests -j"${JOBS:-2}" > "$WS/run_tests.log" 2>&1) || rc=1
  grep -E "^\[ *(RUN|  FAILED|  PASSED) *\]|^\[ROSTEST\]|^\[ROSUNIT\]|FAILURE|ERROR:" "$WS/run_tests.log" | grep -v "OK \]" | tail -n 40 || true
fi

if [ $pytest_only -eq 0 ]; then
  echo "[hdif] install space (tools/install_space_test.sh)"
  bash "$root/tools/install_space_test.sh" || rc=1
fi

echo "[hdif] lint (ruff check, ruff format --check, clang-format)"
(cd "$root" && python3 -m ruff check --quiet . && python3 -m ruff format --check --quiet .) || { echo "[hdif] ruff: fix the above (ruff check --fix; ruff format)"; rc=1; }
(cd "$root" && find include src bench test \( -name '*.cpp' -o -name '*.hpp' \) -print0 | xargs -0 clang-format --dry-run -Werror) ||
  { echo "[hdif] clang-format: run clang-format -i on the files above"; rc=1; }

echo "[hdif] pytest"
mkdir -p "$results/hdif"
(cd "$root" && python3 -m pytest -q -p no:cacheprovider test/unit --junitxml="$results/hdif/pytest-unit.xml" "$@")
prc=$?
# pytest exits 5 when it collected nothing: that is a failure of the suite, not a pass.
[ $prc -eq 0 ] || rc=1

if [ $pytest_only -eq 0 ]; then
  echo "[hdif] summary (catkin_test_results)"
  catkin_test_results --all "$results" > "$WS/test_results.txt" 2>&1 || rc=1
  grep -v "^Skipping" "$WS/test_results.txt" | tail -n 30
fi
# One closing line over every JUnit file: "tests: N passed, N failed".
python3 - "$results" <<'PY'
import sys, pathlib, xml.etree.ElementTree as ET
tests = fail = skip = 0
unreadable = []
for f in pathlib.Path(sys.argv[1]).rglob("*.xml"):
    try:
        root = ET.parse(f).getroot()
    except ET.ParseError:
        # e.g. a rosunit file a test node was killed while writing at rostest shutdown; the
        # rostest-*.xml of its launch file still holds the verdict (catkin_test_results sets rc).
        unreadable.append(f.name)
        continue
    suites = [root] if root.tag == "testsuite" else root.iter("testsuite")
    for s in suites:
        tests += int(s.get("tests", 0))
        fail += int(s.get("failures", 0)) + int(s.get("errors", 0))
        skip += int(s.get("skipped", 0) or s.get("disabled", 0) or 0)
note = f"; unreadable result files (not counted): {', '.join(unreadable)}" if unreadable else ""
print(f"tests: {tests - fail - skip} passed, {fail} failed, {skip} skipped{note}")
PY
exit $rc
