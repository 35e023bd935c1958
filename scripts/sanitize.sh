#!/usr/bin/env bash
# Sanitizer run: configures and builds the CMake presets `asan` (double) and `asan-float`
# (float), AddressSanitizer + UndefinedBehaviorSanitizer, runs ctest in both, then the cffi parity tests
# (tests/test_firmware_*.py and the C parts of tests/test_properties.py) against those sanitizer builds:
# dsmod.cruntime picks the build from DSM_CRUNTIME_BUILD_F64 / DSM_CRUNTIME_BUILD_F32 and compiles its
# module with -fsanitize=address,undefined; the Python process gets the ASan runtime preloaded.
# Usage: scripts/sanitize.sh [extra pytest args]   Env: SANITIZE_PRESETS ("asan asan-float"),
#        SANITIZE_PYTEST=0 to skip the cffi tests.
set -euo pipefail
cd "$(dirname "$0")/.."
PRESETS=${SANITIZE_PRESETS:-"asan asan-float"}
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
for preset in $PRESETS; do
  if ! grep -q "\"name\": \"$preset\"" CMakePresets.json; then
    echo "[sanitize] CMakePresets.json has no preset '$preset'" >&2
    exit 1
  fi
  echo "[sanitize] configure + build $preset"
  cmake --preset "$preset" >/dev/null
  cmake --build --preset "$preset" -j"$(nproc)" | grep -vE '^\[[0-9/ ]+\] (Building|Linking)' || true
  [ "${PIPESTATUS[0]}" -eq 0 ] || { echo "[sanitize] build of $preset failed" >&2; exit 1; }
  echo "[sanitize] ctest $preset"
  ctest --preset "$preset"
done
[ "${SANITIZE_PYTEST:-1}" = 1 ] || exit 0

# cffi parity tests against the sanitizer builds
f64_dir=build/asan; f32_dir=build/asan-float
for d in "$f64_dir" "$f32_dir"; do
  grep -q '"sanitize": true' "$d/firmware/dsm_build.json" || { echo "[sanitize] $d is not a sanitizer build" >&2; exit 1; }
done
cc=$(.venv/bin/python -c "import json,sys;print(json.load(open(sys.argv[1]))['c_compiler'])" "$f64_dir/firmware/dsm_build.json")
case "$(basename "$cc")" in
  *clang*) asan_rt=$("$cc" -print-file-name=libclang_rt.asan-x86_64.so) ;;
  *) asan_rt=$("$cc" -print-file-name=libasan.so) ;;
esac
[ -f "$asan_rt" ] || { echo "[sanitize] ASan runtime not found ($asan_rt)" >&2; exit 1; }
tests=()
for t in tests/test_firmware_*.py tests/test_properties.py; do
  [ "$t" = tests/test_firmware_asan.py ] || tests+=("$t")  # that file runs this very check itself
done
echo "[sanitize] pytest ${tests[*]} against $f64_dir and $f32_dir (LD_PRELOAD=$asan_rt)"
# Python itself is not instrumented and keeps memory until exit: no leak report for the interpreter.
# PYTHONMALLOC=malloc puts Python's buffers (the blobs handed to the loader) under ASan's redzones;
# DSM_ASAN_CHILD=1 tells tests/test_firmware_asan.py that it already runs under the sanitizer.
DSM_CRUNTIME_BUILD_F64=$f64_dir DSM_CRUNTIME_BUILD_F32=$f32_dir LD_PRELOAD="$asan_rt" PYTHONMALLOC=malloc \
  DSM_ASAN_CHILD=1 ASAN_OPTIONS="detect_leaks=0:abort_on_error=1" UBSAN_OPTIONS="$UBSAN_OPTIONS" \
  .venv/bin/python -m pytest -q -p no:cacheprovider "${tests[@]}" "$@"
echo "[sanitize] done: ctest and cffi parity tests clean under ASan + UBSan (${PRESETS})"
