#!/usr/bin/env bash
# The Python LCM message types: lcm-gen makes the package `dsm` (the LCM package name on the wire) from
# lcm_types/*.lcm; its modules are committed as host_tools/dsmod/msg (imported as dsmod.msg).
# Usage: scripts/gen_lcm_types.sh [OUT_DIR]   (default host_tools/dsmod/msg; tests/test_lcm_types.py
# generates into a temporary folder and compares)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-host_tools/dsmod/msg}"
lcm_gen="$(dirname "${PYTHON:-.venv/bin/python}")/lcm-gen"
[[ -x "$lcm_gen" ]] || { echo "gen_lcm_types.sh: $lcm_gen not found (the pip lcm wheel)" >&2; exit 1; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$lcm_gen" -p --ppath "$tmp" lcm_types/*.lcm
mkdir -p "$out"
rm -f "$out"/*.py
cp "$tmp"/dsm/*.py "$out"/
