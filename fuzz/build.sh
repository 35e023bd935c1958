#!/usr/bin/env bash
# Builds the libFuzzer harnesses against the firmware sources directly, with clang-14 and
# -fsanitize=fuzzer,address,undefined, in double and float:
#   build/fuzz/{f64,f32}/fuzz_blob_loader, build/fuzz/{f64,f32}/fuzz_controller, build/fuzz/{f64,f32}/fuzz_obstacles
# The models fuzz_controller and fuzz_obstacles embed are trained from the shipped demonstrations and exported with
# `dsmod export` (fuzz/gen_seeds.py models), so the harness always runs the current exporter's output.
# Usage: fuzz/build.sh [OUTDIR]   (env CC overrides clang-14; FUZZ_HARNESSES="fuzz_obstacles ..." builds only
# those of fuzz_blob_loader fuzz_controller fuzz_obstacles)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-build/fuzz}
HARNESSES=${FUZZ_HARNESSES:-"fuzz_blob_loader fuzz_controller fuzz_obstacles"}
CC=${CC:-clang-14}
command -v "$CC" >/dev/null || { echo "fuzz/build.sh: $CC not found (apt-get install clang-14 libclang-rt-14-dev)" >&2; exit 1; }
mkdir -p "$OUT/models"
.venv/bin/python fuzz/gen_seeds.py models "$OUT/models"
SRC=(firmware/src/dsm_crc32.c firmware/src/dsm_info.c firmware/src/dsm_model.c firmware/src/dsm_kinematics.c
     firmware/src/dsm_gmr.c firmware/src/dsm_dynamics.c firmware/src/dsm_linalg.c firmware/src/dsm_controller.c
     firmware/src/dsm_modulation.c firmware/src/dsm_obstacle.c firmware/src/dsm_field.c firmware/src/dsm_math.c)
# -fno-sanitize-recover: any UBSan report is fatal (libFuzzer records it as a crash)
FLAGS=(-std=c11 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
       -Wall -Wextra -Ifirmware/include -Ifirmware/src -Ifuzz)
for real in f64 f32; do
  defs=()
  [ "$real" = f32 ] && defs=(-DDSM_REAL_FLOAT=1)
  mkdir -p "$OUT/$real"
  for h in $HARNESSES; do
    case $h in fuzz_blob_loader|fuzz_controller|fuzz_obstacles) ;; *) continue ;; esac  # others: their own script
    models=()
    [ "$h" = fuzz_blob_loader ] || models=("$OUT/models/fz_models_$real.c")
    "$CC" "${FLAGS[@]}" "${defs[@]}" -o "$OUT/$real/$h" "fuzz/$h.c" "${models[@]}" "${SRC[@]}" -lm
  done
done
echo "fuzz/build.sh: built $HARNESSES in $OUT/{f64,f32}/"
