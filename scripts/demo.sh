#!/usr/bin/env bash
# The main job: set everything up, then
#  1. the paper's 1-D example: train, export, reproduce from a new start (Python reference and C runtime);
#  2. the Hoap2 bucket grasp over LCM: train on the shipped kinesthetic demonstrations (LCM log), export the
#     parameter blob, run the controller node against the simulated joint server (private network
#     namespace, lockstep) and grasp the bucket at a position moved from the demonstrated one, with and
#     without modulation, side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
out=${DSM_OUT:-out}
mkdir -p "$out"

echo
echo "== the paper's 1-D example (Fig. 4): train, export, reproduce from a new start"
dsmod train data/demos/paper1d -o "$out/paper1d.npz" -K 6
dsmod export "$out/paper1d.npz" -o "$out/paper1d.bin" --header "$out/paper1d.h"
dsmod reproduce "$out/paper1d.npz" --start-theta 0.3 -o "$out/paper1d_traj.csv" --plot "$out/paper1d_traj.png"
dsmod reproduce "$out/paper1d.npz" --start-theta 0.3 --engine c -o "$out/paper1d_traj_c.csv"

echo
echo "== Hoap2 bucket grasp over LCM (the paper's §5.2, Fig. 8): modulated vs unmodulated"
dsmod train data/bucket/demos.lcmlog --robot hoap2 -o "$out/bucket.npz"
dsmod export "$out/bucket.npz" -o "$out/bucket.bin"
dsmod sim --blob "$out/bucket.bin" --compare --json "$out/bucket_sim.json"
echo
echo "outputs in $out/"
