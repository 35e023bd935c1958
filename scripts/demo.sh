#!/usr/bin/env bash
# The main job: set everything up, then train on the shipped demonstrations, export the parameter blob,
# reproduce offline (Python reference and C runtime), and run the LCM simulation loop: grasp the bucket at a
# position moved from the demonstrated one, with and without modulation, side by side.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
out=${DSM_OUT:-out}
mkdir -p "$out"

echo "== 1-D seed example (Fig. 4): train, export, reproduce from a new start"
dsmod train data/demos/seed1d -o "$out/seed1d.npz" -K 6
dsmod export "$out/seed1d.npz" -o "$out/seed1d.bin" --header "$out/seed1d.h"
dsmod reproduce "$out/seed1d.npz" --start-theta 0.3 -o "$out/seed1d_traj.csv" --plot "$out/seed1d_traj.png"

if [ -d data/demos/hoap2_reach ]; then
  echo "== Hoap2 reach from above: train, export, reproduce to a moved goal"
  dsmod train data/demos/hoap2_reach --robot hoap2 -o "$out/hoap2.npz" -K 6
  dsmod export "$out/hoap2.npz" -o "$out/hoap2.bin"
  dsmod info "$out/hoap2.bin"
  dsmod reproduce "$out/hoap2.npz" --goal-x 0.10,0.14,-0.03 -o "$out/hoap2_traj.csv" --plot "$out/hoap2_traj.png"
fi
