#!/usr/bin/env bash
# Soak of the real-time loop: joint server + controller node at 500 Hz (node --period-ms 2,
# hoap2_sim --rate 500) in a private network namespace, with a CPU-bound process beside it, the goal
# alternating between two handle positions every 2 s.
#
#   scripts/soak.sh [SECONDS] [OUT]      default 300 s, OUT = out/soak
#
# Writes OUT.json and OUT.md: deadline misses, tick interval and jitter p50/p99/max (µs), joint server
# overruns, timeouts, rejected messages, commands checked / unsafe. Exit status 0 when no command was unsafe.
# Needs the host build (cmake --preset host && cmake --build --preset host). Environment: PYTHON (default
# .venv/bin/python), SOAK_RATE (Hz, default 500), SOAK_NO_HOG=1 (without the CPU-bound process).
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-300}
out=${2:-out/soak}
args=(--seconds "$secs" --out "$out" --rate "${SOAK_RATE:-500}")
if [[ "${SOAK_NO_HOG:-0}" == 1 ]]; then args+=(--no-hog); fi
export PYTHONPATH="$PWD/host_tools${PYTHONPATH:+:$PYTHONPATH}"
exec "${PYTHON:-.venv/bin/python}" -m dsmod.cli soak "${args[@]}"
