"""Peak joint velocities of offline reproductions against those of the demonstrations they come from.

In velocity modulation the desired velocity is ξ̇^d = v^s2 + γ(k)·(ξ̇^o − v^s1): the reaching DS's own velocity
plus γ times the GMR mean's residual over the replay DS (numerics.md §5). With γ0 = 2, γ(k) = γ0 (1 − k/T)² is
above 1 for the first 29 % of T, so where the demonstrated velocity rises fast the command can exceed it; the
safety stage bounds every joint step at vmax·tick (the robot description's vmax). This script measures, for the
shipped bucket model (K by the default criterion), the default reproduction and a γ0 sweep, both modulations.

    .venv/bin/python bench/velocity_peaks.py
"""

from __future__ import annotations

import numpy as np
from dsmod.core.paths import REPO
from dsmod.core.reproduce import reproduce
from dsmod.core.train import train, training_data
from dsmod.loop.lcmlog import load_demos


def main() -> int:
    demos = load_demos(REPO / "data/bucket/demos.lcmlog", robot="hoap2")
    model = train(demos, robot="hoap2", progress=lambda msg: None)
    m, tick = model.m, model.tick
    names = model.robot.joint_names if model.robot is not None else [f"q{j}" for j in range(model.n)]
    raw = np.max([np.max(np.abs(np.diff(d.theta, axis=0) / np.diff(d.t)[:, None]), axis=0) for d in demos], axis=0)
    td = training_data(demos, robot="hoap2")
    demo_peak_tick = int(np.argmax(np.max(np.abs(td.velocities[:, :, m:]), axis=(0, 2))))
    gmr = np.max(np.abs(model.gmr(np.arange(model.n_steps, dtype=float)).mean[:, m:]), axis=0) / tick
    print(f"bucket model K={model.n_components}, T={model.n_steps}; joints {', '.join(names)}")
    print(f"demonstrations, max |dθ/dt| per joint [rad/s]: {np.round(raw, 2)} (resampled peak at tick "
          f"{demo_peak_tick})")
    print(f"GMR mean velocity, max per joint [rad/s]:    {np.round(gmr, 2)}")
    print(f"vmax of the robot description [rad/s]:       {model.robot.vmax}")
    for modulation in ("velocity", "acceleration"):
        for g0 in (0.0, 1.0, 2.0, 3.0, 4.0):
            if modulation == "acceleration" and g0 != 2.0:
                continue  # γ is not used in acceleration mode
            tr = reproduce(model, gamma0=g0, modulation=modulation)
            peak = np.max(np.abs(tr.dtheta), axis=0) / tick
            j = int(np.argmax(peak))
            k = int(np.argmax(np.abs(tr.dtheta[:, j])))
            xdd = np.max(np.abs(tr.xi_dot_d[:, m:]), axis=0) / tick
            clamped = int(np.sum(np.isclose(np.abs(tr.dtheta), model.robot.vmax * tick, rtol=0, atol=1e-12)))
            print(f"{modulation:12s} γ0={g0:g}: max |θ̇*| per joint {np.round(peak, 2)}; peak {peak[j]:.2f} rad/s "
                  f"({names[j]}) at tick {k} (γ={tr.gamma[k]:.2f}); max desired θ̇^d {np.round(xdd, 2)}; "
                  f"ticks at vmax: {clamped}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
