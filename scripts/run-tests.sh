#!/usr/bin/env bash
# Runs every test: the Python suite (pytest) and the firmware's unit and simulation tests (ctest).
# pytest's exit code 5 ("no tests collected") is a failure here, never a silent pass.
set -uo pipefail
cd "$(dirname "$0")/.."
status=0

if [ -f firmware/CMakeLists.txt ]; then
  cmake -S firmware -B build/firmware-host -DCMAKE_BUILD_TYPE=Debug >/dev/null && \
    cmake --build build/firmware-host -j 2 >/dev/null && \
    (cd build/firmware-host && ctest --output-on-failure) || status=1
fi

python3 -m pytest --durations=15 "$@"  # the slowest tests in the log: a stall shows up there
rc=$?
if [ $rc -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  rc=1
fi
[ $rc -ne 0 ] && status=$rc
exit $status
