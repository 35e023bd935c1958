"""x86-64 instructions per autonomous tick at the bucket model's size (docs/autonomous.md, "Cost").

    .venv/bin/python bench/autonomous_tick.py [--components K] [--jobs-dir DIR]

Trains the bucket model (data/bucket/demos.lcmlog, K components, the time GMM: the version-2 blob the runtime's
loader reads) and the autonomous field (dsmod.core.autonomous.fit_field, the same K), writes the version-3 blob
with the field section, builds bench/autonomous_tick.c against the runtime's sources at -O2 (double), and counts
with callgrind REPS movements of T + 1 ticks and of 0 ticks: the difference over REPS·(T + 1) is the cost of one
tick's steps 1-6a (dsm_field_step: FK and Jacobian, the field, W, Eq. 21, the guard) plus the step bound. The
controller's own bookkeeping and the limit clamp are not in it. Prints one JSON line. Needs valgrind.
"""

from __future__ import annotations

import argparse
import json
import re
import struct
import subprocess
import sys
import tempfile
import zlib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REPS = 20


def _blobs(k: int, out: Path) -> tuple[Path, Path, int]:
    sys.path.insert(0, str(REPO / "host_tools"))
    import dsmod
    from dsmod.core.autonomous import field_section, fit_field
    from dsmod.core.dataset import training_data
    from dsmod.core.export import to_blob

    demos = dsmod.load_demos(REPO / "data/bucket/demos.lcmlog")
    model = dsmod.train(demos, n_components=k, robot="hoap2", progress=lambda _m: None)
    data = training_data(demos, robot="hoap2")
    field = fit_field(data.positions, data.velocities, data.m, k)
    v2 = to_blob(model, real="f64")
    body = bytearray(v2[:-4] + field_section(field, 8))
    struct.pack_into("<I", body, 4, 3)
    flags = struct.unpack_from("<I", body, 12)[0]
    struct.pack_into("<I", body, 12, (flags & ~1) | (1 << 4))  # the autonomous mode's code 2
    struct.pack_into("<I", body, 36, len(body) + 4)
    v3 = bytes(body + struct.pack("<I", zlib.crc32(bytes(body)) & 0xFFFFFFFF))
    p2, p3 = out / "model_v2.bin", out / "field_v3.bin"
    p2.write_bytes(v2)
    p3.write_bytes(v3)
    return p2, p3, int(model.n_steps)


def _count(exe: Path, p2: Path, p3: Path, ticks: int, out: Path) -> int:
    cg = out / f"callgrind.{ticks}"
    r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}", str(exe), str(p2), str(p3),
                        str(REPS), str(ticks)], capture_output=True, text=True, check=True)
    m = re.search(r"Collected\s*:\s*(\d+)", r.stderr) or re.search(r"refs:\s*([\d,]+)", r.stderr)
    if m is None:
        raise RuntimeError(f"no instruction count in callgrind's output: {r.stderr[-300:]}")
    return int(m.group(1).replace(",", ""))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--components", type=int, default=10, help="K of the model and the field (default 10)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="dsmod-autonomous-bench-") as tmp:
        out = Path(tmp)
        p2, p3, t_steps = _blobs(args.components, out)
        exe = out / "autonomous_tick"
        srcs = [str(p) for p in sorted((REPO / "firmware/src").glob("*.c"))]
        subprocess.run(["gcc", "-std=c11", "-O2", f"-I{REPO / 'firmware/include'}", f"-I{REPO / 'firmware/src'}",
                        str(REPO / "bench/autonomous_tick.c"), *srcs, "-lm", "-o", str(exe)], check=True)
        base = _count(exe, p2, p3, 0, out)
        full = _count(exe, p2, p3, t_steps + 1, out)
    per_tick = (full - base) / (REPS * (t_steps + 1))
    print(json.dumps({"K": args.components, "T": t_steps, "instructions_per_tick": round(per_tick, 1)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
