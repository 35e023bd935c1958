"""Loop runs per second, fresh processes vs persistent workers, and the lockstep tick rate through LCM.

``bash bench/run.sh --only workers [--merge]`` (bench/bench.py's section "workers") or on its own
``python bench/loop_rate.py [--smoke] [--json OUT]``:

* runs per second: the experiment's rows (``dsmod experiment bucket --grid 1x1 --sub-grid 1x1 --starts 8
  --parts rows -j 2``, the measurement of the issue that asked for the workers; ``--smoke``: ``--quick``) on
  the kinematic and the MuJoCo joint server, once with every run in fresh processes (``DSMOD_WORKERS=0``: a
  namespace, a joint server and a node per run, as before) and once through the persistent workers of
  dsmod.loop.workers (the default); runs / wall time of the command (training excluded: one model file for
  all), and whether both gave the same runs (every outcome field of the experiment's JSON, run for run);
* lockstep ticks per second through LCM, one worker: a run held for N ticks (``min_ticks = max_ticks = N``)
  through a worker's joint server and node, its movement's wall time, and the CPU time per tick of each
  process of the worker (the orchestrator, dsm_node, hoap2_sim; /proc).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
PY = sys.executable
TARGET_RUNS = {"kinematic": 10.0, "mujoco": 5.0}  # runs per second on 2 cores (persistent)
TARGET_TICKS = 5000.0  # lockstep ticks per second per worker
TICKS = 3000


def _env(workers: bool) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "host_tools"), env.get("PYTHONPATH")]))
    env["DSMOD_WORKERS"] = "1" if workers else "0"
    return env


def _outcomes(path: Path) -> list[dict[str, Any]]:
    d = json.loads(path.read_text())
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for part in sorted(d["runs"]) for r in d["runs"][part]]


def compare(fresh: Path, persistent: Path) -> dict[str, int]:
    """Run for run, the experiment's outcomes of both: how many equal, how many differ, and of those how many
    are a loop error on one side (the loop could not run: not a difference of the two ways of running it)."""
    a, b = _outcomes(fresh), _outcomes(persistent)
    same = sum(x == y for x, y in zip(a, b, strict=False))
    err = [(str(x.get("outcome", "")).startswith("error"), str(y.get("outcome", "")).startswith("error"))
           for x, y in zip(a, b, strict=False) if x != y]
    return {"runs": len(a), "runs_other": len(b), "same": same, "differ": len(err),
            "error_fresh": sum(e for e, _ in err), "error_persistent": sum(e for _, e in err),
            "differ_without_error": sum(not (e or f) for e, f in err)}


def rows_rate(work: Path, model: Path, physics: str, workers: bool, smoke: bool) -> dict[str, Any]:
    """The experiment's rows through the loop: runs, wall seconds, runs per second."""
    tag = f"{physics}-{'persistent' if workers else 'fresh'}"
    js, md = work / f"{tag}.json", work / f"{tag}.md"
    design = ["--quick"] if smoke else ["--grid", "1x1", "--sub-grid", "1x1", "--starts", "8"]
    argv = [PY, "-m", "dsmod.cli", "experiment", "bucket", *design, "--parts", "rows", "-j", "2",
            "--model", str(model), "--json", str(js), "-o", str(md)]
    if physics != "kinematic":
        argv += ["--physics", physics]
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    p = subprocess.run(argv, env=_env(workers), cwd=REPO, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(argv[2:])}: exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]}")
    meta = json.loads(js.read_text())["meta"]
    runs = int(meta["loop_runs"])
    return {"physics": physics, "workers": workers, "runs": runs, "wall_s": wall,
            "experiment_wall_s": float(meta["wall_time_s"]), "runs_per_s": runs / float(meta["wall_time_s"]),
            "load_at_start": load0, "load_at_end": os.getloadavg()[0], "json": str(js),
            "command": "dsmod experiment bucket " + " ".join(design) + " --parts rows -j 2"
            + ("" if physics == "kinematic" else f" --physics {physics}")}


# ---- the tick rate, measured inside a namespace by this file itself -------------------------------------
def _cpu(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _ticks_inside(blob: str, physics: str, n: int) -> dict[str, Any]:
    from dsmod.loop import sim, workers
    from dsmod.loop.spec import SimSpec

    spec = SimSpec.of(blob=blob, avoid=False, max_ticks=n, min_ticks=n, physics=physics)
    work = Path(tempfile.mkdtemp(prefix="dsmod-ticks-"))
    spec, plan = sim._prepare(spec, work, lambda _m: None)
    srv = workers._Server(work)
    try:
        srv.run(1, spec.replace(max_ticks=5, min_ticks=5), plan, lambda _e: None)  # processes up, reset once
        pids = {"orchestrator": os.getpid(), **{k: p.pid for k, p in srv.children.procs.items()}}
        c0 = {k: _cpu(p) for k, p in pids.items()}
        t0 = time.monotonic()
        r = srv.run(2, spec, plan, lambda _e: None)
        wall = time.monotonic() - t0
        c1 = {k: _cpu(p) for k, p in pids.items()}
    finally:
        srv.close()
    ticks = int(r["ticks"])
    return {"physics": physics, "ticks": ticks, "wall_s": wall, "ticks_per_s": ticks / wall,
            "cpu_us_per_tick": {k: 1e6 * (c1[k] - c0[k]) / ticks for k in pids}, "load": os.getloadavg()[0]}


def ticks_rate(blob: Path, physics: str, n: int) -> dict[str, Any]:
    from dsmod.loop import netns

    p = netns.run([PY, str(Path(__file__).resolve()), "--ticks-inside", str(blob), physics, str(n)],
                  env=_env(True), capture_output=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"tick rate ({physics}): exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]}")
    out: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    return out


# ---- the section ---------------------------------------------------------------------------------------
def measure(work: Path, smoke: bool = False, say: Any = print) -> dict[str, Any]:
    from dsmod.core.export import to_blob
    from dsmod.core.train import train
    from dsmod.loop.lcmlog import load_demos
    from dsmod.loop.spec import DEFAULT_DEMOS

    work.mkdir(parents=True, exist_ok=True)
    model_path, blob = work / "model.npz", work / "params.bin"
    model = train(load_demos(DEFAULT_DEMOS, robot="hoap2"), robot="hoap2")  # K by BIC: the experiment's
    model.save(model_path)
    blob.write_bytes(to_blob(model, real="f64"))
    out: dict[str, Any] = {"cores": os.cpu_count(), "K": model.n_components, "T": model.n_steps,
                           "rows": [], "ticks": []}
    for physics in ("kinematic", "mujoco"):
        pair = []
        for workers in (False, True):
            say(f"loop_rate: rows, {physics}, {'persistent workers' if workers else 'fresh processes'} ...")
            r = rows_rate(work, model_path, physics, workers, smoke)
            say(f"loop_rate:   {r['runs']} runs in {r['experiment_wall_s']:.1f} s = {r['runs_per_s']:.2f} runs/s")
            pair.append(r)
        pair[1]["compare"] = compare(Path(pair[0]["json"]), Path(pair[1]["json"]))
        pair[1]["same_runs"] = pair[1]["compare"]["differ"] == 0 and pair[1]["compare"]["runs"] == pair[1][
            "compare"]["runs_other"]
        out["rows"] += pair
    for physics in ("kinematic", "mujoco"):
        n = 300 if smoke else TICKS
        say(f"loop_rate: lockstep ticks, {physics}, {n} ticks ...")
        t = ticks_rate(blob, physics, n)
        say(f"loop_rate:   {t['ticks_per_s']:.0f} ticks/s")
        out["ticks"].append(t)
    return out


def render(r: dict[str, Any]) -> list[str]:
    def met(v: float, target: float) -> str:
        return "met" if v >= target else "**missed**"

    rows = r["rows"]
    cmd = rows[0]["command"]
    lines = [f"The experiment's rows through the loop (`{cmd}`, and with `--physics mujoco`; one model file, "
             f"K = {r['K']}, T = {r['T']}; the experiment's own wall time, training excluded), every run in fresh "
             "processes (`DSMOD_WORKERS=0`: a namespace, a joint server and a node per run, the loop as before) and "
             f"through 2 persistent workers (dsmod.loop.workers, the default); {r['cores']} cores.", "",
             "| plant | processes | runs | wall [s] | runs / s | × fresh | same runs as fresh | load avg start / end |",
             "|---|---|---:|---:|---:|---:|---|---|"]
    fresh = {x["physics"]: x for x in rows if not x["workers"]}
    for x in rows:
        f = fresh[x["physics"]]
        speed = x["runs_per_s"] / f["runs_per_s"] if f["runs_per_s"] > 0 else float("nan")
        c = x.get("compare")
        same = "" if not x["workers"] else ("yes" if x.get("same_runs") else "**no**")
        if x["workers"] and c is not None and not x.get("same_runs"):
            same += (f": {c['same']} of {c['runs']} equal; of the {c['differ']} others {c['error_fresh']} a loop error "
                     f"in fresh processes, {c['error_persistent']} in the workers, {c['differ_without_error']} "
                     "both ran")
        lines.append(f"| {x['physics']} | {'persistent' if x['workers'] else 'fresh'} | {x['runs']} | "
                     f"{x['experiment_wall_s']:.1f} | {x['runs_per_s']:.2f} | {speed:.1f} | {same} | "
                     f"{x['load_at_start']:.1f} / {x['load_at_end']:.1f} |")
    lines += ["", "| lockstep through LCM, one worker | ticks | wall [s] | ticks / s | CPU µs / tick: orchestrator, "
              "dsm_node, hoap2_sim | load avg |", "|---|---:|---:|---:|---|---:|"]
    for t in r["ticks"]:
        c = t["cpu_us_per_tick"]
        lines.append(f"| {t['physics']} | {t['ticks']} | {t['wall_s']:.2f} | {t['ticks_per_s']:.0f} | "
                     f"{c.get('orchestrator', 0):.0f}, {c.get('dsm_node', 0):.0f}, {c.get('hoap2_sim', 0):.0f} | "
                     f"{t['load']:.1f} |")
    for x in rows:
        if x["workers"]:
            tgt = TARGET_RUNS[x["physics"]]
            lines.append(f"- Target ≥ {tgt:g} runs/s on 2 cores ({x['physics']}, persistent): "
                         f"{x['runs_per_s']:.2f} — {met(x['runs_per_s'], tgt)}.")
    for t in r["ticks"]:
        lines.append(f"- Target ≥ {TARGET_TICKS:,.0f} lockstep ticks/s per worker ({t['physics']}): "
                     f"{t['ticks_per_s']:,.0f} — {met(t['ticks_per_s'], TARGET_TICKS)}.")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["--ticks-inside"]:
        print(json.dumps(_ticks_inside(args[1], args[2], int(args[3]))))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--json", dest="json_path")
    a = ap.parse_args(args)
    with tempfile.TemporaryDirectory(prefix="dsmod-loop-rate-") as tmp:
        r = measure(Path(tmp), a.smoke, say=lambda m: print(m, file=sys.stderr))
    if a.json_path:
        Path(a.json_path).write_text(json.dumps(r, indent=1) + "\n")
    print("\n".join(render(r)))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(REPO / "host_tools"))
    sys.exit(main())
