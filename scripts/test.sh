#!/usr/bin/env bash
# Sets everything up (scripts/setup.sh), then runs every test:
#   1. ruff on the Python sources, mypy on the package (configuration in pyproject.toml), clang-format on the
#      C sources of firmware/ and fuzz/ (style in .clang-format);
#   2. the C unit tests (ctest) in the double and float builds;
#   3. the sanitizer run: ASan + UBSan builds in both precisions, their ctest, and the cffi parity tests
#      against them (scripts/sanitize.sh);
#   4. the libFuzzer harnesses, each for a bounded time, failing on any finding (fuzz/run.sh);
#   5. pytest: the Python reference against independent oracles, the C runtime against the reference
#      (cffi), the board image under QEMU, the LCM loop end to end inside a private network namespace.
# Extra arguments go to pytest. Env: DSM_FUZZ_SECONDS (60 per harness and precision), DSM_SKIP_SLOW=1 skips
# steps 3 and 4 (for a quick local run; CI runs everything).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "[test] ruff"
.venv/bin/ruff check host_tools tests scripts bench fuzz
echo "[test] mypy"
.venv/bin/mypy
echo "[test] clang-format"
git ls-files -z 'firmware/*.[ch]' 'fuzz/*.[ch]' | xargs -0 .venv/bin/clang-format --dry-run --Werror
for preset in host host-float; do
  echo "[test] ctest ($preset)"
  ctest --preset "$preset"
done
if [ "${DSM_SKIP_SLOW:-0}" != 1 ]; then
  echo "[test] sanitizers"
  bash scripts/sanitize.sh
  echo "[test] fuzzing"
  bash fuzz/run.sh "${DSM_FUZZ_SECONDS:-60}"
fi
echo "[test] pytest"
.venv/bin/python -m pytest -q -p no:cacheprovider "$@"
