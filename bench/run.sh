#!/usr/bin/env bash
# The one benchmark command:   bash bench/run.sh            (full run, ~5-10 min, writes bench/RESULTS.md)
#                              bash bench/run.sh --smoke    (tiny sizes, writes nothing unless -o FILE)
#                              bash bench/run.sh --only tick,scaling,m4,training,lcm
#                              bash bench/run.sh --only tick,m4 --merge   (the other sections kept from
#                                                                          bench/RESULTS.md, marked as kept)
# Needs the set-up of scripts/setup.sh (.venv, the host build with dsm_node and hoap2_sim, valgrind, QEMU,
# arm-none-eabi-gcc). OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE are unset for this command only, so numpy runs
# its native kernel (RESULTS.md names it); tests and CI keep them.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  echo "bench: .venv missing: run 'bash scripts/setup.sh' first" >&2
  exit 2
fi
exec env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE .venv/bin/python bench/bench.py "$@"
