#!/usr/bin/env bash
# Sets up whatever is missing (scripts/setup.sh), then runs every test: the
# C++ suite with ctest (built with the package, so the core compiles once)
# and the Python suite with pytest. Exits non-zero when any test fails.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
PYTHON=${PYTHON:-python3}

DCDC_SETUP_TESTS=1 scripts/setup.sh || { echo "test: setup failed" >&2; exit 1; }

# The C++ suite was built with the package (setup.sh, DCDC_SETUP_TESTS=1) in
# build-py/<wheel tag>; without it (e.g. an older build dir), a Python-free
# build in build/.
tests_dir=$(dirname "$(ls -t build-py/*/CTestTestfile.cmake 2>/dev/null | head -1)" 2>/dev/null)
if [ -z "$tests_dir" ] || [ "$tests_dir" = . ] || ! ls "$tests_dir"/cpp/*_test >/dev/null 2>&1; then
  generator=()
  if [ ! -f build/CMakeCache.txt ] && command -v ninja >/dev/null; then generator=(-G Ninja); fi
  cmake -S . -B build "${generator[@]}" -DCMAKE_BUILD_TYPE=Release >/dev/null || exit 1
  cmake --build build -j 2 || { echo "test: C++ build failed" >&2; exit 1; }
  tests_dir=build
fi

status=0
echo "== ctest ($tests_dir)"
DCDC_THREADS=${DCDC_THREADS:-1} ctest --test-dir "$tests_dir" --output-on-failure -j 2 || status=1
echo "== pytest"
# Two workers (pytest-xdist): most flights run in lockstep and the rest keep
# margins for a busy machine, so the suite's results do not depend on load.
workers=()
if "$PYTHON" -c "import xdist" 2>/dev/null; then workers=(-n "${DCDC_TEST_WORKERS:-2}"); fi
# The workers already use every core: one core thread each (tests that
# compare thread counts set their own), so no test waits on a starved thread.
[ ${#workers[@]} -gt 0 ] && export DCDC_THREADS=${DCDC_THREADS:-1}
"$PYTHON" -m pytest tests -p no:benchmark "${workers[@]}" || status=1
if [ $status -ne 0 ]; then echo "test: FAILED" >&2; else echo "test: all passed"; fi
exit $status
