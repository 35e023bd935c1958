"""Cortex-M4F figures of the benchmark: the board image's flash and static RAM, the runtime objects' text,
the worst tick stack, and instructions per tick counted under QEMU.

The board image (firmware/board, cmake preset cortex-m4) is built into ``build/bench/cortex-m4`` with
``DSM_BOARD_K=8``, so that it runs the same K = 8 Hoap2 model as the host tick benchmark. The instruction
count single-steps whole ``dsm_controller_step`` calls through QEMU's gdb stub: this module speaks the gdb
remote serial protocol itself (a few packets: breakpoint, continue, step, read register) over a Unix socket,
so no cross gdb (gdb-multiarch) is needed. QEMU's gdb single-step runs one guest instruction per step with
interrupts and timers masked (its default sstep flags), so the count of steps from the function's first
instruction to the return address is the number of instructions executed by that call. The lowest stack
pointer seen while stepping gives the call's measured stack, libm included.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

BOARD_K = 8


def _run(argv: list[str], timeout: float = 600, cwd: Path | None = None, env: dict[str, str] | None = None) -> str:
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env, check=False)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or r.stdout.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"{Path(argv[0]).name} exited with {r.returncode}: {tail}")
    return r.stdout


def build(repo: Path, bdir: Path, env: dict[str, str] | None = None, python: Path | None = None) -> None:
    """The cortex-m4 preset of ``repo`` (this repository or the baseline's tree) into ``bdir``; ``env`` and
    ``python`` for the board's model training (the baseline trains with its own dsmod)."""
    extra = [f"-DDSM_PYTHON={python}"] if python is not None else []
    _run(["cmake", "--preset", "cortex-m4", "-B", str(bdir), f"-DDSM_BOARD_K={BOARD_K}", *extra], cwd=repo, env=env)
    _run(["cmake", "--build", str(bdir)], cwd=repo, timeout=900, env=env)


def size_berkeley(path: Path) -> list[dict[str, Any]]:
    """arm-none-eabi-size rows: text, data, bss, filename."""
    rows = []
    for line in _run(["arm-none-eabi-size", "-t", str(path)]).splitlines()[1:]:
        f = line.split()
        if len(f) >= 6 and f[0].isdigit():
            rows.append({"text": int(f[0]), "data": int(f[1]), "bss": int(f[2]), "name": " ".join(f[5:])})
    return rows


def symbols(elf: Path) -> dict[str, tuple[int, int]]:
    """name → (address without the Thumb bit, size) of the ELF's function symbols."""
    out: dict[str, tuple[int, int]] = {}
    for line in _run(["arm-none-eabi-nm", "-S", "--defined-only", str(elf)]).splitlines():
        f = line.split()
        if len(f) == 4 and f[2] in ("T", "t"):
            out[f[3]] = (int(f[0], 16) & ~1, int(f[1], 16))
    return out


# ---- gdb remote serial protocol ------------------------------------------------------------------------
class Rsp:
    """Minimal gdb remote-protocol client (no-ack mode is not assumed: acks are sent and skipped)."""

    def __init__(self, path: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                self.sock.connect(path)
                break
            except OSError:
                self.sock.close()
                if time.monotonic() > deadline:
                    raise RuntimeError(f"QEMU's gdb stub did not open {path}") from None
                time.sleep(0.05)
        self.sock.settimeout(timeout)
        self.buf = b""

    def _read(self) -> bytes:
        while True:
            i = self.buf.find(b"$")
            if i >= 0:
                j = self.buf.find(b"#", i)
                if j >= 0 and len(self.buf) >= j + 3:
                    pkt = self.buf[i + 1:j]
                    self.buf = self.buf[j + 3:]
                    self.sock.sendall(b"+")
                    return pkt
            chunk = self.sock.recv(65536)
            if not chunk:
                raise RuntimeError("QEMU closed the gdb connection")
            self.buf += chunk

    def cmd(self, data: str) -> str:
        raw = data.encode()
        self.sock.sendall(b"$" + raw + b"#" + f"{sum(raw) % 256:02x}".encode())
        while True:
            pkt = self._read().decode()
            if not (pkt.startswith("O") and pkt != "OK"):  # skip console output packets (O + hex)
                return pkt

    def regs(self) -> list[int]:
        """r0..r15 from a 'g' packet (32-bit little-endian each)."""
        r = self.cmd("g")
        if len(r) < 128 or r.startswith("E"):
            raise RuntimeError(f"gdb stub: cannot read the registers: {r[:40]!r}")
        return [int.from_bytes(bytes.fromhex(r[8 * i:8 * i + 8]), "little") for i in range(16)]

    def reg(self, num: int) -> int:
        return self.regs()[num]

    def close(self) -> None:
        try:
            self.sock.sendall(b"$k#6b")
        except OSError:
            pass
        self.sock.close()


def count_ticks(elf: Path, func: str = "dsm_controller_step", sample_ticks: tuple[int, ...] = (0, 1, 100),
                timeout: float = 240.0) -> dict[str, Any]:
    """Single-step whole calls of ``func`` (the calls numbered in ``sample_ticks``, 0-based) under
    qemu-system-arm -M mps2-an386; returns the steps and the lowest SP of each call."""
    syms = symbols(elf)
    if func not in syms:
        raise RuntimeError(f"{elf.name} has no symbol {func}")
    addr = syms[func][0]
    with tempfile.TemporaryDirectory(prefix="dsmod-qemu-") as tmp:
        sock = os.path.join(tmp, "gdb.sock")
        qemu = subprocess.Popen(
            ["qemu-system-arm", "-M", "mps2-an386", "-display", "none", "-monitor", "none", "-serial", "none",
             "-semihosting-config", "enable=on,target=native", "-kernel", str(elf), "-S",
             "-gdb", f"unix:{sock},server=on,wait=off"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        t0 = time.monotonic()
        samples: list[dict[str, Any]] = []
        try:
            g = Rsp(sock)
            g.cmd("?")
            sp_top = g.reg(13)
            ok = g.cmd(f"Z0,{addr:x},2")
            if ok != "OK":
                raise RuntimeError(f"gdb stub refused the breakpoint: {ok!r}")
            call = -1
            ended = False
            for want in sorted(sample_ticks):
                while call < want:
                    stop = g.cmd("c")
                    if not stop.startswith("T") and not stop.startswith("S"):
                        ended = True  # the image exited before this call: keep the samples so far
                        break
                    call += 1
                if ended:
                    if not samples:
                        raise RuntimeError(f"the image never called {func} ({stop!r})")
                    break
                if time.monotonic() - t0 > timeout:
                    raise RuntimeError("instruction count timed out")
                regs = g.regs()
                ret, sp0 = regs[14] & ~1, regs[13]
                g.cmd(f"z0,{addr:x},2")
                steps, sp_min = 0, sp0
                while True:
                    g.cmd("s")
                    steps += 1
                    regs = g.regs()
                    pc, sp = regs[15], regs[13]
                    sp_min = min(sp_min, sp)
                    if pc == ret and sp >= sp0:
                        break
                    if steps > 10_000_000:
                        raise RuntimeError("no return from the stepped call")
                samples.append({"call": want, "instructions": steps, "stack_bytes": sp0 - sp_min})
                g.cmd(f"Z0,{addr:x},2")
            if not ended:
                g.close()
        finally:
            qemu.kill()
            _, err = qemu.communicate(timeout=30)
    return {"func": func, "samples": samples, "sp_top": sp_top, "seconds": time.monotonic() - t0,
            "qemu_stderr": (err or "").strip()[-300:]}


# ---- the section -----------------------------------------------------------------------------------------
def _stack_report(report: Path) -> dict[str, Any]:
    """Worst stacks from firmware/board's dsm_board_report.txt (cmake/dsm_stack.py, -fstack-usage + .ci)."""
    out: dict[str, Any] = {}
    if not report.is_file():
        return out
    for line in report.read_text().splitlines():
        m = re.match(r"worst stack (\S+): (\d+) B\s+\((.*)\)", line)
        if m:
            out[m.group(1)] = {"bytes": int(m.group(2)), "path": m.group(3)}
        if line.startswith("not counted"):
            out["_not_counted"] = line.split(":", 1)[1].strip()
    return out


def measure(repo: Path, bdir: Path, work: Path, smoke: bool = False,
            log: Callable[[str], None] = print, env: dict[str, str] | None = None,
            python: Path | None = None) -> dict[str, Any]:
    log(f"m4: building the cortex-m4 preset of {repo} into {bdir} (DSM_BOARD_K={BOARD_K})")
    build(repo, bdir, env, python)
    res: dict[str, Any] = {"K": BOARD_K}
    lib = bdir / "firmware" / "libdsm.a"
    objs = [r for r in size_berkeley(lib) if not r["name"].startswith("(TOTALS)")]
    res["runtime_objects"] = {r["name"].split()[0]: r["text"] for r in objs}
    res["runtime_text"] = sum(r["text"] for r in objs)
    res["runtime_data_bss"] = sum(r["data"] + r["bss"] for r in objs)
    elf = bdir / "firmware" / "board" / "dsm_board.elf"
    if not elf.is_file():
        res["image_error"] = f"{elf} was not built (firmware/board missing?)"
        return res
    row = size_berkeley(elf)[0]
    res["image"] = {"text": row["text"], "data": row["data"], "bss": row["bss"]}
    syms = symbols(elf)
    res["image_runtime_text"] = sum(sz for name, (_, sz) in syms.items() if name.startswith("dsm_"))
    res["stack"] = _stack_report(bdir / "firmware" / "board" / "dsm_board_report.txt")
    log("m4: counting instructions of dsm_controller_step under QEMU (gdb single-step)")
    res["qemu"] = count_ticks(elf, sample_ticks=(0, 1) if smoke else (0, 1, 2, 100, 200))
    return res


def _figures(r: dict[str, Any]) -> dict[str, int | None]:
    """The table's figures of one measurement (None where not measured)."""
    out: dict[str, int | None] = {"runtime_text": r["runtime_text"], "image_flash": None, "static_ram": None,
                                  "tick_stack": None, "stack_qemu": None, "instr": None}
    if "image" in r:
        im = r["image"]
        out["image_flash"] = im["text"] + im["data"]
        out["static_ram"] = im["data"] + im["bss"]
        st = r.get("stack", {}).get("dsm_controller_step")
        out["tick_stack"] = st["bytes"] if st else None
        q = r.get("qemu", {}).get("samples", [])
        if q:
            out["stack_qemu"] = max(s["stack_bytes"] for s in q)
            instr = sorted(s["instructions"] for s in q)
            out["instr"] = instr[len(instr) // 2]
    return out


def render(r: dict[str, Any], tgt: dict[str, int], verdict: Callable[..., str],
           base: dict[str, Any] | None = None, base_name: str = "baseline") -> list[str]:
    out = [f"Built with `cmake --preset cortex-m4 -B build/bench/cortex-m4 -DDSM_BOARD_K={r['K']}` "
           "(arm-none-eabi-gcc, -Os, Cortex-M4F hard float, dsm_real = float); the board image carries the same "
           f"K = {r['K']} Hoap2 model as the tick section, compiled in (dsm_params.h)"
           + (f"; {base_name}: the same preset of the baseline's tree, its model from its own dsmod." if base else ".")
           , "", f"| figure | value | {base_name if base else ''} | target | |", "|---|---:|---:|---:|---|"]
    now, old = _figures(r), (_figures(base) if base else {})
    rows = [
        ("runtime_text", "runtime's own code: text of libdsm.a's objects", "runtime_text", True),
        ("image_flash", "whole image flash (text + .data initialisers), libm and semihosting I/O included",
         "image_flash", True),
        ("static_ram", "static RAM (data + bss), default maxima (16 components, 16 joints, 2 effectors)",
         "static_ram", True),
        ("tick_stack", "worst tick stack, static (-fstack-usage + call graph; libm not counted)", "tick_stack", False),
        ("stack_qemu", "tick stack measured under QEMU (lowest SP while stepping, libm included)", "tick_stack",
         False),
        ("instr", "instructions per tick (float), median of the stepped calls", "instr", False),
    ]

    def cell(v: int | None, kib: bool, unit: str) -> str:
        if v is None:
            return "–"
        return f"{v:,} B ({v / 1024:.1f} KiB)" if kib else f"{v:,}{unit}"

    for key, label, tkey, kib in rows:
        v = now.get(key)
        if v is None:
            continue
        t = tgt[tkey]
        unit = " B" if "stack" in key else ""
        tcell = f"≤ {t // 1024} KiB" if kib else f"≤ {t:,}{unit}"
        out.append(f"| {label} | {cell(v, kib, unit)} | {cell(old.get(key), kib, unit) if base else ''} | {tcell} | "
                   f"{verdict(v, t)} |")
    if "image" in r:
        im = r["image"]
        st = r.get("stack", {}).get("dsm_controller_step")
        q = r.get("qemu", {}).get("samples", [])
        out.append("")
        out.append(f"Image sections (arm-none-eabi-size): text {im['text']:,} B, data {im['data']:,} B, bss "
                   f"{im['bss']:,} B; the linker kept {r['image_runtime_text']:,} B of dsm_* functions (gc-sections).")
        if st:
            path = str(st["path"]).replace(f"{Path(__file__).resolve().parents[1]}/", "")  # repository-relative
            out.append(f"Static worst path of the tick: {path}; not counted: "
                       f"{r['stack'].get('_not_counted', '?')}.")
        if q:
            out.append("Stepped calls of dsm_controller_step (call number = tick k of the board's movement): "
                       + ", ".join(f"k = {s['call']}: {s['instructions']:,} instructions, {s['stack_bytes']} B "
                                   "stack" for s in q)
                       + f" ({r['qemu']['seconds']:.0f} s of single-stepping through QEMU's gdb stub).")
    else:
        out.append("")
        out.append(f"Board image **not measured**: {r.get('image_error')}")
    out.append("Per object (text, bytes): " + ", ".join(f"{k} {v:,}" for k, v in r["runtime_objects"].items()))
    return out
