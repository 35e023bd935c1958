#!/usr/bin/env bash
# Sets everything up, then runs every test: ruff, the C unit tests (ctest, double and float),
# and the pytest suites (Python reference, cffi parity with the C runtime, board image under QEMU,
# end-to-end LCM loop inside a private network namespace).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "[test] ruff"
.venv/bin/ruff check host_tools tests scripts bench
for preset in host host-float; do
  if [ -d "build/$preset" ]; then
    echo "[test] ctest ($preset)"
    ctest --test-dir "build/$preset" --output-on-failure
  fi
done
echo "[test] pytest"
.venv/bin/python -m pytest -q "$@"
