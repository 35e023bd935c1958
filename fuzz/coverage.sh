#!/usr/bin/env bash
# Source coverage of the firmware reached by the fuzz corpora (seed corpus + what fuzz/run.sh found in
# build/fuzz/work/): builds the harnesses with clang's source-based coverage, replays every corpus input
# once (-runs=0) and prints llvm-cov's per-file report of firmware/src.
# Usage: fuzz/coverage.sh [REAL]   (f64 default; f32 for the float build)
set -euo pipefail
cd "$(dirname "$0")/.."
REAL=${1:-f64}
OUT=build/fuzz-cov/$REAL
mkdir -p "$OUT"
[ -f build/fuzz/models/fz_models_$REAL.c ] || .venv/bin/python fuzz/gen_seeds.py models build/fuzz/models
SRC=(firmware/src/dsm_crc32.c firmware/src/dsm_info.c firmware/src/dsm_model.c firmware/src/dsm_kinematics.c
     firmware/src/dsm_gmr.c firmware/src/dsm_dynamics.c firmware/src/dsm_linalg.c firmware/src/dsm_controller.c
     firmware/src/dsm_modulation.c firmware/src/dsm_obstacle.c firmware/src/dsm_field.c firmware/src/dsm_math.c)
defs=(); [ "$REAL" = f32 ] && defs=(-DDSM_REAL_FLOAT=1)
FLAGS=(-std=c11 -g -O0 -fsanitize=fuzzer -fprofile-instr-generate -fcoverage-mapping -Ifirmware/include -Ifirmware/src
       -Ifuzz)
clang-14 "${FLAGS[@]}" "${defs[@]}" -o "$OUT/fuzz_blob_loader" fuzz/fuzz_blob_loader.c "${SRC[@]}" -lm
clang-14 "${FLAGS[@]}" "${defs[@]}" -o "$OUT/fuzz_controller" fuzz/fuzz_controller.c \
  build/fuzz/models/fz_models_$REAL.c "${SRC[@]}" -lm
clang-14 "${FLAGS[@]}" "${defs[@]}" -o "$OUT/fuzz_obstacles" fuzz/fuzz_obstacles.c \
  build/fuzz/models/fz_models_$REAL.c "${SRC[@]}" -lm
profiles=()
for h in fuzz_blob_loader fuzz_controller fuzz_obstacles; do
  dirs=("fuzz/corpus/$h"); [ -d "build/fuzz/work/$REAL/$h" ] && dirs+=("build/fuzz/work/$REAL/$h")
  LLVM_PROFILE_FILE="$OUT/$h.profraw" DSMOD_FUZZ_KNOWN=nan-clip "$OUT/$h" -runs=0 "${dirs[@]}" >/dev/null 2>&1 || true
  profiles+=("$OUT/$h.profraw")
done
llvm-profdata-14 merge -o "$OUT/all.profdata" "${profiles[@]}"
llvm-cov-14 report "$OUT/fuzz_blob_loader" -object "$OUT/fuzz_controller" -object "$OUT/fuzz_obstacles" -instr-profile="$OUT/all.profdata" \
  "${SRC[@]}"
