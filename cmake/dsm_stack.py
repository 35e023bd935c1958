"""Print the board image's memory figures: flash (text) and static RAM (data + bss) from arm-none-eabi-size,
and the worst-case stack of the runtime's entry points from GCC's -fstack-usage / -fcallgraph-info=su files
(.ci, VCG call graphs with each function's frame size). The call graph must be acyclic (no recursion) and
every frame static (no VLA/alloca): otherwise this exits 1 and the build fails. Library functions outside
the compiled sources (libm's sinf, expf ...) have no .ci node: they are listed, not counted.

usage: dsm_stack.py --size arm-none-eabi-size --elf IMAGE.elf --objdir DIR [--objdir DIR] [--report FILE]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

ROOTS = ("dsm_controller_step", "dsm_controller_set_goal", "dsm_controller_init", "dsm_model_load", "main")
NODE = re.compile(r'node:\s*\{\s*title:\s*"([^"]+)"\s*label:\s*"([^"]*)"')
EDGE = re.compile(r'edge:\s*\{\s*sourcename:\s*"([^"]+)"\s*targetname:\s*"([^"]+)"')
FRAME = re.compile(r"(\d+) bytes \(([a-z,]+)\)")


def parse(objdirs: list[Path]) -> tuple[dict[str, tuple[int, str]], dict[str, set[str]]]:
    frames: dict[str, tuple[int, str]] = {}
    calls: dict[str, set[str]] = {}
    files = [f for d in objdirs for f in sorted(d.rglob("*.ci"))]
    if not files:
        sys.exit(f"dsm_stack.py: no .ci files under {', '.join(map(str, objdirs))}")
    for f in files:
        text = f.read_text()
        for title, label in NODE.findall(text):
            m = FRAME.search(label.replace("\\n", "\n"))
            if m:
                frames[title] = (int(m.group(1)), m.group(2))
            calls.setdefault(title, set())
        for src, dst in EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    return frames, calls


def worst(fn: str, frames, calls, stack: list[str], memo: dict[str, tuple[int, list[str]]],
          external: set[str]) -> tuple[int, list[str]]:
    if fn in stack:
        sys.exit(f"dsm_stack.py: recursion: {' -> '.join(stack[stack.index(fn):] + [fn])}")
    if fn in memo:
        return memo[fn]
    own = frames.get(fn, (0, "external"))[0]
    if fn not in frames:
        external.add(fn)
    best, path = 0, []
    for callee in sorted(calls.get(fn, ())):
        depth, p = worst(callee, frames, calls, stack + [fn], memo, external)
        if depth > best:
            best, path = depth, p
    memo[fn] = (own + best, [fn] + path)
    return memo[fn]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", required=True)
    ap.add_argument("--elf", required=True)
    ap.add_argument("--objdir", action="append", required=True, type=Path)
    ap.add_argument("--report", type=Path)
    a = ap.parse_args()
    out = subprocess.run([a.size, "-B", a.elf], check=True, capture_output=True, text=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    frames, calls = parse(a.objdir)
    dynamic = [f for f, (_, q) in frames.items() if "dynamic" in q]
    if dynamic:
        sys.exit(f"dsm_stack.py: dynamic stack frames (VLA/alloca) in {', '.join(sorted(dynamic))}")
    lines = [
        f"board image {Path(a.elf).name}: flash (text) {text} B, .data {data} B, .bss {bss} B; "
        f"static RAM (data+bss) {data + bss} B; flash incl. .data image {text + data} B",
    ]
    memo: dict[str, tuple[int, list[str]]] = {}
    external: set[str] = set()
    for root in ROOTS:
        if root not in calls and root not in frames:
            continue
        depth, path = worst(root, frames, calls, [], memo, external)
        lines.append(f"worst stack {root}: {depth} B  ({' > '.join(path)})")
    ext = sorted(e for e in external if not e.startswith("__builtin"))
    lines.append(f"not counted (library code without .ci): {', '.join(ext) if ext else 'none'}")
    report = "\n".join(lines)
    print(report)
    if a.report:
        a.report.write_text(report + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
