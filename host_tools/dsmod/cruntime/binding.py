"""The C runtime (``firmware/``) from Python through cffi in API mode, against the CMake-built ``libdsm.so``.

``load(real)`` compiles, on first use, a small extension module against the library of the CMake build
(``build/host`` for ``"f64"``, ``build/host-float`` for ``"f32"``; another build directory with
``build_dir=`` or the environment variable ``DSM_CRUNTIME_BUILD_F64`` / ``DSM_CRUNTIME_BUILD_F32``) into a
cache directory ``build/cffi-<build name>/`` with the library's directory as rpath. The module is rebuilt
when the headers or the build facts (``<build>/firmware/dsm_build.json``) change. Its declarations are
not written here: :func:`cdef_source` preprocesses the public headers with the build's definitions and
compiler, so a declaration added to a header is in the binding at the next import. Builds with
``DSM_SANITIZE=ON`` give a module compiled with ``-fsanitize=address,undefined``: the Python process must
then run with the ASan runtime preloaded (``LD_PRELOAD=$(gcc -print-file-name=libasan.so)``).

:class:`CController` mirrors :class:`dsmod.Controller` (``set_goal``, ``step``, ``last``, ``g2``, ``k``), so
``dsmod.reproduce(..., engine="c")`` (or ``"c-f32"``) runs an exported model through the firmware; the
stages of the tick are methods of :class:`CRuntime` so each can be checked alone.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import importlib.util
import json
import math
import os
import re
import struct
import subprocess
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core import modulation as modes
from ..core.controller import DEFAULT_GAMMA0, ControllerConfig, ControllerError, TickRecord
from ..core.export import BlobError, Real, to_blob
from ..core.model import Model
from ..core.obstacles import Obstacle, ObstacleGoalWarning
from ..core.paths import REPO
from ..core.robot import Robot
from ..core.status import Status, status_name

if TYPE_CHECKING:
    from ..core.reproduce import ControllerFactory, Trajectory

__all__ = [
    "CRuntime",
    "CModel",
    "CController",
    "CRuntimeError",
    "load",
    "reproduce_c",
]

_DEFAULT_BUILD = {"f64": "host", "f32": "host-float"}
_UMBRELLA = "dsm/dsm.h"


class CRuntimeError(RuntimeError):
    """The C runtime cannot be used: library not built, or the binding does not match it."""


# ---- the cdef: the public headers as the build's compiler sees them ----------------------------------
def _defines(info: dict[str, Any]) -> list[tuple[str, str]]:
    """The public compile definitions of the build (firmware/CMakeLists.txt DSM_PUBLIC_DEFS), from its facts."""
    defines = [("DSM_MAX_COMPONENTS", str(int(info["max_components"]))),
               ("DSM_MAX_JOINTS", str(int(info["max_joints"]))),
               ("DSM_MAX_EFFECTORS", str(int(info["max_effectors"])))]
    if info["real"] == "f32":
        defines.append(("DSM_REAL_FLOAT", "1"))
    return defines


_LINEMARKER = re.compile(r'^#\s*(?:line\s+)?\d+\s+"([^"]*)"')
_DROP_KEYWORDS = re.compile(r"\b(?:__extension__|__inline__|__inline|__restrict__|__restrict|restrict)\b")


def _balanced_end(text: str, start: int, open_ch: str, close_ch: str) -> int:
    """Index just past the bracket that closes the one at ``text[start]``."""
    depth = 0
    for i in range(start, len(text)):
        if text[i] == open_ch:
            depth += 1
        elif text[i] == close_ch:
            depth -= 1
            if depth == 0:
                return i + 1
    raise CRuntimeError(f"unbalanced {open_ch}{close_ch} in the preprocessed headers")


def _strip_calls(text: str, names: tuple[str, ...]) -> str:
    """``text`` without every ``name(...)`` (balanced parentheses) of ``names``, and a ``;`` right after."""
    pat = re.compile(r"\b(?:" + "|".join(map(re.escape, names)) + r")\s*\(")
    while (m := pat.search(text)) is not None:
        end = _balanced_end(text, m.end() - 1, "(", ")")
        tail = re.match(r"\s*;", text[end:])
        if tail is not None and names != ("__attribute__",):
            end += tail.end()
        text = text[: m.start()] + text[end:]
    return text


def _strip_bodies(text: str) -> str:
    """Function definitions (inline functions of a header) reduced to their declarations: ``) {...}`` → ``);``.
    Braces that open a struct, union or enum body are kept."""
    out: list[str] = []
    pos = 0
    while (i := text.find("{", pos)) >= 0:
        if re.search(r"\)\s*$", text[pos:i]):
            out.append(text[pos:i].rstrip() + ";")
            pos = _balanced_end(text, i, "{", "}")
        else:
            out.append(text[pos : i + 1])
            pos = i + 1
    out.append(text[pos:])
    return "".join(out)


def cdef_source(include: Path, defines: Sequence[tuple[str, str]], cc: str = "cc") -> str:
    """The declarations of the public headers (``include``/dsm/dsm.h and what it includes from ``include``)
    as the C compiler ``cc`` preprocesses them with ``defines``, in the form ``cffi.FFI.cdef`` parses: only
    the text that comes from files under ``include`` (the system headers' typedefs are cffi's own), without
    ``_Static_assert``, ``__attribute__((...))``, ``static``/``inline`` and function bodies."""
    cmd = [cc, "-E", "-std=c11", "-I", str(include), *(f"-D{k}={v}" for k, v in defines), "-x", "c", "-"]
    try:
        res = subprocess.run(cmd, input=f'#include "{_UMBRELLA}"\n', capture_output=True, text=True, check=False)
    except OSError as exc:
        raise CRuntimeError(f"{cc}: cannot run the C preprocessor: {exc}") from None
    if res.returncode != 0:
        raise CRuntimeError(f"preprocessing {include / _UMBRELLA} failed: {res.stderr.strip()}")
    root = include.resolve()
    keep, lines = False, []
    for line in res.stdout.splitlines():
        m = _LINEMARKER.match(line)
        if m is not None:
            keep = Path(m.group(1)).resolve().is_relative_to(root)
        elif keep and not line.startswith("#"):
            lines.append(line)
    text = "\n".join(lines)
    text = _strip_calls(text, ("_Static_assert", "static_assert"))
    text = _strip_calls(text, ("__attribute__",))
    text = _strip_bodies(text)
    text = _DROP_KEYWORDS.sub("", text)
    text = re.sub(r"\b(?:static\s+)?inline\b", "", text)
    text = re.sub(r"^\s*static\s+", "", text, flags=re.M)
    return re.sub(r"\n\s*\n+", "\n", text).strip() + "\n"


def _build_dir(real: str, build_dir: str | Path | None) -> Path:
    if real not in _DEFAULT_BUILD:
        raise ValueError(f"real must be 'f64' or 'f32', got {real!r}")
    if build_dir is None:
        env = os.environ.get(f"DSM_CRUNTIME_BUILD_{real.upper()}")
        build_dir = env if env else REPO / "build" / _DEFAULT_BUILD[real]
    return Path(build_dir).resolve()


def _import_from(path: Path, name: str) -> Any:
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise CRuntimeError(f"{path}: cannot import the compiled cffi module")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _compile(build: Path, info: dict[str, Any]) -> Any:
    """Compile (once per content hash) and import the cffi module for the library of ``build``."""
    try:
        import cffi
    except ImportError:
        raise CRuntimeError("the C runtime's binding needs cffi, which is not installed: "
                            "pip install cffi (scripts/setup.sh installs it)") from None

    real = info["real"]
    include = Path(info["include"])
    lib_path = Path(info["library"])
    defines = _defines(info)
    cdef = cdef_source(include, defines, str(info.get("c_compiler") or "cc"))
    h = hashlib.sha256()
    h.update(cdef.encode())
    h.update(json.dumps(info, sort_keys=True).encode())
    for header in sorted((include / "dsm").glob("*.h")):
        h.update(header.name.encode())
        h.update(header.read_bytes())
    tag = h.hexdigest()[:12]
    modname = f"_dsm_cffi_{real}_{tag}"
    cache = REPO / "build" / f"cffi-{build.name}"
    cache.mkdir(parents=True, exist_ok=True)
    existing = sorted(cache.glob(f"{modname}*.so"))
    if existing and existing[0].stat().st_mtime >= lib_path.stat().st_mtime:
        return _import_from(existing[0], modname)
    extra_c = ["-O1", "-std=c11"]
    extra_l: list[str] = []
    if info.get("sanitize"):
        extra_c += ["-fsanitize=address,undefined", "-fno-omit-frame-pointer"]
        extra_l += ["-fsanitize=address,undefined"]
    ffi = cffi.FFI()
    try:
        ffi.cdef(cdef)
    except (cffi.CDefError, cffi.FFIError) as exc:
        raise CRuntimeError(f"cffi cannot parse the declarations of {include / _UMBRELLA}: {exc}") from None
    ffi.set_source(
        modname,
        f'#include "{_UMBRELLA}"\n',
        include_dirs=[str(include)],
        library_dirs=[str(lib_path.parent)],
        runtime_library_dirs=[str(lib_path.parent)],
        libraries=[lib_path.name[3:].split(".so")[0]],
        define_macros=defines,
        extra_compile_args=extra_c,
        extra_link_args=extra_l,
    )
    with open(cache / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            out = ffi.compile(tmpdir=str(cache), verbose=False)
        except Exception as exc:  # distutils/setuptools raise several types
            raise CRuntimeError(f"compiling the cffi module against {lib_path} failed: {exc}") from None
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return _import_from(Path(out), modname)


_RUNTIMES: dict[Path, CRuntime] = {}


def load(real: str = "f64", build_dir: str | Path | None = None) -> CRuntime:
    """The C runtime of precision ``real`` ("f64" or "f32") from the CMake build (see module docstring)."""
    build = _build_dir(real, build_dir)
    if build in _RUNTIMES:
        return _RUNTIMES[build]
    facts = build / "firmware" / "dsm_build.json"
    if not facts.is_file():
        preset = _DEFAULT_BUILD[real]
        env = f"DSM_CRUNTIME_BUILD_{real.upper()}"
        where = f"{env}={os.environ[env]}" if build_dir is None and os.environ.get(env) else str(build)
        raise CRuntimeError(
            f"{where}: no C runtime build there (firmware/{facts.name} missing); run "
            f"`cmake --preset {preset} && cmake --build --preset {preset}` (or scripts/setup.sh)"
            + (f", or point {env} at a build directory" if where.startswith(env) else "")
        )
    info = json.loads(facts.read_text())
    if info["real"] != real:
        raise CRuntimeError(f"{build} is a {info['real']} build, {real} was asked for")
    if not Path(info["library"]).is_file():
        raise CRuntimeError(f"{info['library']}: libdsm.so not built; run `cmake --build {build}`")
    mod = _compile(build, info)
    rt = CRuntime(mod.ffi, mod.lib, real, build, info)
    _RUNTIMES[build] = rt
    return rt


def blob_real(blob: bytes) -> str | None:
    """The real type a blob's header names (its real size at offset 8: 4 "f32", 8 "f64"); None when the
    bytes are no blob or the size is neither (the loader then says what is wrong)."""
    if len(blob) < 12 or bytes(blob[:4]) != b"DSMB":
        return None
    return {4: "f32", 8: "f64"}.get(int.from_bytes(bytes(blob[8:12]), "little"))


# ---- the runtime -------------------------------------------------------------------------------------
class CRuntime:
    """One loaded libdsm (one precision). Array arguments are numpy arrays; results are float64 copies."""

    def __init__(self, ffi: Any, lib: Any, real: str, build: Path, info: dict[str, Any]) -> None:
        self.ffi, self.lib, self.real, self.build, self.info = ffi, lib, real, build, info
        self.dtype = np.dtype(np.float32 if real == "f32" else np.float64)
        self.ctype = "float" if real == "f32" else "double"
        if lib.dsm_info_real_size() != self.dtype.itemsize:
            raise CRuntimeError(f"{build}: library real size {lib.dsm_info_real_size()} != {real}")
        self.max_components = int(lib.dsm_info_max_components())
        self.max_joints = int(lib.dsm_info_max_joints())
        self.max_effectors = int(lib.dsm_info_max_effectors())

    def __repr__(self) -> str:
        return (f"CRuntime({self.real}, {self.build}, maxima K={self.max_components} n={self.max_joints} "
                f"E={self.max_effectors})")

    # helpers
    def _in(self, a: ArrayLike, size: int | None = None) -> tuple[Any, NDArray]:
        arr = np.array(np.asarray(a, dtype=float).reshape(-1), dtype=self.dtype, copy=True)  # never alias
        if size is not None and arr.size != size:
            raise ValueError(f"expected {size} values, got {arr.size}")
        if arr.size == 0:  # a valid pointer for zero-length inputs
            arr = np.zeros(1, dtype=self.dtype)
        return self.ffi.cast(f"{self.ctype} *", self.ffi.from_buffer(arr)), arr

    def _out(self, size: int) -> tuple[Any, NDArray]:
        arr = np.zeros(max(size, 1), dtype=self.dtype)
        return self.ffi.cast(f"{self.ctype} *", self.ffi.from_buffer(arr)), arr

    def r(self, v: float) -> float:
        """``v`` rounded to this build's dsm_real."""
        return float(self.dtype.type(v))

    @staticmethod
    def status_name(status: int) -> str:
        return status_name(status)

    # stages
    def crc32(self, data: bytes) -> int:
        return int(self.lib.dsm_crc32(data, len(data)))

    def load_status(self, blob: bytes) -> int:
        """The status of dsm_model_load on ``blob`` (the bytes are copied into a buffer of exactly
        their length, so a read past the end is a read past the allocation)."""
        buf = self.ffi.new("uint8_t[]", max(len(blob), 1))
        self.ffi.memmove(buf, blob, len(blob))
        model = self.ffi.new("dsm_model *")
        return int(self.lib.dsm_model_load(model, buf, len(blob)))

    def model(self, blob: bytes) -> CModel:
        return CModel(self, blob)

    def chol_factor(self, a: ArrayLike) -> tuple[int, NDArray[np.float64]]:
        a = np.asarray(a, dtype=float)
        n = a.shape[0]
        p, arr = self._in(a, n * n)
        st = int(self.lib.dsm_chol_factor(p, n))
        return st, arr[: n * n].astype(float).reshape(n, n)

    def chol_solve(self, lower: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        lower = np.asarray(lower, dtype=float)
        n = lower.shape[0]
        lp, _la = self._in(lower, n * n)
        bp, _ba = self._in(b, n)
        xp, xa = self._out(n)
        self._check(self.lib.dsm_chol_solve(lp, n, bp, xp), "dsm_chol_solve")
        return xa[:n].astype(float)

    def eq21(self, W_theta: ArrayLike, W_x: ArrayLike, J: ArrayLike, theta_dot_d: ArrayLike,
             x_dot_d: ArrayLike) -> tuple[int, NDArray[np.float64]]:
        wt = np.asarray(W_theta, dtype=float).reshape(-1)
        wx = np.asarray(W_x, dtype=float).reshape(-1)
        n, m = wt.size, wx.size
        jp, _j = self._in(np.asarray(J, dtype=float).reshape(-1), m * n)
        wxp, _a = self._in(wx, m)
        wtp, _b = self._in(wt, n)
        xdp, _c = self._in(x_dot_d, m)
        tdp, _d = self._in(theta_dot_d, n)
        op, oa = self._out(n)
        st = int(self.lib.dsm_eq21_solve(m, n, jp, wxp, wtp, xdp, tdp, op))
        return st, oa[:n].astype(float)

    def ds_update(self, v: ArrayLike, xi: ArrayLike, goal: ArrayLike, alpha: float, beta: float
                  ) -> NDArray[np.float64]:
        v = np.asarray(v, dtype=float).reshape(-1)
        d = v.size
        vp, va = self._in(v, d)
        xp, _x = self._in(xi, d)
        gp, _g = self._in(goal, d)
        self._check(self.lib.dsm_ds_update(d, alpha, beta, gp, xp, vp), "dsm_ds_update")
        return va[:d].astype(float)

    def gamma(self, k: int, T: int, gamma0: float = DEFAULT_GAMMA0) -> float:
        return float(self.lib.dsm_gamma(gamma0, k, T))

    # obstacles (docs/numerics.md §8)
    def obstacles(self, obstacles: Sequence[Obstacle]) -> Any:
        """A ``dsm_obstacle[]`` (at least one entry) holding ``obstacles`` field for field, each number
        rounded to dsm_real (nothing is checked here: that is dsm_obstacle_check's job)."""
        arr = self.ffi.new("dsm_obstacle[]", max(len(obstacles), 1))
        for i_ob, ob in enumerate(obstacles):
            c = arr[i_ob]
            c.shape = int(ob.shape)
            c.flags = int(ob.flags) & 0xFFFFFFFF
            for i in range(3):
                c.p[i] = float(ob.p[i])
                c.q[i] = float(ob.q[i])
                c.size[i] = float(ob.size[i])
                c.v[i] = float(ob.velocity[i])
            c.yaw = float(ob.yaw)
        return arr

    def obstacle_check(self, obstacle: Obstacle) -> int:
        """The status of dsm_obstacle_check."""
        return int(self.lib.dsm_obstacle_check(self.obstacles([obstacle])))

    def obstacle_distance(self, obstacle: Obstacle, x: ArrayLike) -> tuple[int, float, NDArray[np.float64]]:
        """dsm_obstacle_distance: (status, d, n) at the point ``x`` (3,); d and n are NaN on failure."""
        xp, _x = self._in(x, 3)
        d = self.ffi.new(f"{self.ctype} *")
        np_, na = self._out(3)
        st = int(self.lib.dsm_obstacle_distance(self.obstacles([obstacle]), xp, d, np_))
        if st != 0:
            return st, math.nan, np.full(3, np.nan)
        return st, float(d[0]), na[:3].astype(float)

    def _check(self, status: int, what: str) -> None:
        if status != 0:
            raise ControllerError(f"{what}: {self.status_name(status)}", int(status))


class CModel:
    """A dsm_model loaded from blob bytes (raises :class:`dsmod.core.export.BlobError` with the loader's status)."""

    def __init__(self, rt: CRuntime, blob: bytes) -> None:
        self.rt = rt
        self.blob = bytes(blob)
        self._buf = rt.ffi.new("uint8_t[]", self.blob)
        self.ptr = rt.ffi.new("dsm_model *")
        st = int(rt.lib.dsm_model_load(self.ptr, self._buf, len(self.blob)))
        self.status = st
        if st != 0:
            other = blob_real(self.blob)
            hint = ""
            if st == Status.DSM_E_REAL and other not in (None, rt.real):
                hint = (f" (an {other} blob on the {rt.real} runtime: CController(blob) picks the runtime by the "
                        f"blob, or give real={other!r})")
            raise BlobError(rt.status_name(st), f"dsm_model_load refused the blob{hint}")
        s = self.ptr
        self.K, self.n, self.E, self.m, self.d, self.T = s.K, s.n, s.E, s.m, s.d, s.T
        # a version-3 blob carries the learnt field of the autonomous mode (dsm_field_load of the same bytes)
        self.field: Any = None
        if struct.unpack_from("<I", self.blob, 4)[0] >= 3:
            self.field = rt.ffi.new("dsm_field *")
            fst = int(rt.lib.dsm_field_load(self.field, self._buf, len(self.blob)))
            if fst != 0:
                raise BlobError(rt.status_name(fst), "dsm_field_load refused the blob's field section")

    def __repr__(self) -> str:
        """One line: the runtime's real type and the model's sizes."""
        return f"CModel({self.rt.real}, K={self.K}, T={self.T}, m={self.m}, n={self.n}, {len(self.blob)} bytes)"

    def gmr(self, tau: float, variance: str | int | None = None
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(h, mean, var) at τ."""
        rt = self.rt
        if variance is None:
            var_mode = int(self.ptr.variance)
        elif isinstance(variance, str):
            var_mode = {"paper": 0, "moment": 1}[variance]
        else:
            var_mode = int(variance)
        hp, ha = rt._out(self.K)
        mp, ma = rt._out(self.d)
        vp, va = rt._out(self.d)
        rt._check(rt.lib.dsm_gmr(self.ptr, tau, var_mode, hp, mp, vp), "dsm_gmr")
        return ha[: self.K].astype(float), ma[: self.d].astype(float), va[: self.d].astype(float)

    def weights(self, var: ArrayLike) -> NDArray[np.float64]:
        rt = self.rt
        vp, _v = rt._in(var, self.d)
        wp, wa = rt._out(self.d)
        rt._check(rt.lib.dsm_gmr_weights(self.ptr, vp, wp), "dsm_gmr_weights")
        return wa[: self.d].astype(float)

    def fk_jacobian(self, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        rt = self.rt
        tp, _t = rt._in(theta, self.n)
        xp, xa = rt._out(self.m)
        jp, ja = rt._out(self.m * self.n)
        rt._check(rt.lib.dsm_fk_jacobian(self.ptr, tp, xp, jp), "dsm_fk_jacobian")
        return xa[: self.m].astype(float), ja[: self.m * self.n].astype(float).reshape(self.m, self.n)

    def clamp(self, theta: ArrayLike) -> NDArray[np.float64]:
        rt = self.rt
        tp, _t = rt._in(theta, self.n)
        op, oa = rt._out(self.n)
        rt._check(rt.lib.dsm_clamp_joints(self.ptr, tp, op), "dsm_clamp_joints")
        return oa[: self.n].astype(float)

    def ik(self, x_goal: ArrayLike) -> tuple[NDArray[np.float64], float]:
        rt = self.rt
        gp, _g = rt._in(x_goal, self.m)
        op, oa = rt._out(self.n)
        res = rt.ffi.new(f"{rt.ctype} *")
        rt._check(rt.lib.dsm_ik(self.ptr, gp, op, res), "dsm_ik")
        return oa[: self.n].astype(float), float(res[0])


class CController:
    """The firmware controller (dsm_controller) with the interface of :class:`dsmod.Controller`.

    ``source`` is blob bytes or a :class:`CModel`; ``real`` None runs blob bytes on the runtime of the blob's
    own real type (f32 → build/host-float, f64 → build/host). alpha/beta/gamma0/modulation/clock/rho_full None → the
    blob's; ``config`` (a :class:`~dsmod.core.controller.ControllerConfig`) gives every field at once (its
    modulation None: the blob's), the keywords then override it. The avoidance stage's fields (``avoid``,
    ``avoid_links``, ``avoid_margin``, ``avoid_influence``, ``avoid_gain``, ``hand_radius``, ``link_radius``,
    ``approach_radius``, ``approach_angle``; None → the DSM_AVOID_* / DSM_APPROACH_* defaults) are
    dsm_controller_config's. :meth:`set_obstacles` gives the obstacles.
    ``set_goal`` raises :class:`ControllerError` on a bad goal; an out-of-workspace goal (DSM_E_WORKSPACE)
    is applied and only reported in ``goal_status`` / ``ik_residual``, as the Python reference does by
    default; a hand goal inside an inflated obstacle (DSM_E_OBSTACLE) is applied and warned
    (:class:`~dsmod.core.obstacles.ObstacleGoalWarning`), as the reference does. ``step`` raises on failure
    unless ``hold_on_error=True``.
    """

    def __init__(self, source: bytes | CModel, real: str | None = None, alpha: float | None = None,
                 beta: float | None = None, gamma0: float | None = None, modulation: str | int | None = None,
                 runtime: CRuntime | None = None, build_dir: str | Path | None = None,
                 clock: str | None = None, rho_full: float | None = None, *,
                 config: ControllerConfig | None = None, avoid: bool | None = None,
                 avoid_links: int | None = None, avoid_margin: float | None = None,
                 avoid_influence: float | None = None, avoid_gain: float | None = None,
                 hand_radius: float | None = None, link_radius: float | None = None,
                 approach_radius: float | None = None, approach_angle: float | None = None) -> None:
        if isinstance(source, CModel):
            self.cmodel = source
            rt = source.rt
        else:
            # real None: the blob's own real type (its header's real size), else the double build
            rt = runtime if runtime is not None else load(real or blob_real(source) or "f64", build_dir)
            self.cmodel = CModel(rt, source)
        self.rt = rt
        ffi, lib = rt.ffi, rt.lib
        cfg = ffi.new("dsm_controller_config *")
        rt._check(lib.dsm_controller_config_default(self.cmodel.ptr, cfg), "dsm_controller_config_default")
        if config is not None:
            cfg.alpha, cfg.beta, cfg.gamma0, cfg.rho_full = config.alpha, config.beta, config.gamma0, config.rho_full
            if config.modulation is not None:
                modulation = config.modulation if modulation is None else modulation
            clock = config.clock if clock is None else clock
            cfg.avoid = int(bool(config.avoid))
            cfg.avoid_links = int(config.avoid_links)
            cfg.avoid_margin, cfg.avoid_influence = config.avoid_margin, config.avoid_influence
            cfg.avoid_gain, cfg.hand_radius, cfg.link_radius = config.avoid_gain, config.hand_radius, config.link_radius
            cfg.approach_radius, cfg.approach_angle = config.approach_radius, config.approach_angle
        for name, value in (("avoid_links", avoid_links), ("avoid_margin", avoid_margin),
                            ("avoid_influence", avoid_influence), ("avoid_gain", avoid_gain),
                            ("hand_radius", hand_radius), ("link_radius", link_radius),
                            ("approach_radius", approach_radius), ("approach_angle", approach_angle)):
            if value is not None:
                setattr(cfg, name, value)
        if avoid is not None:
            cfg.avoid = int(bool(avoid))
        if alpha is not None:
            cfg.alpha = alpha
        if beta is not None:
            cfg.beta = beta
        if gamma0 is not None:
            cfg.gamma0 = gamma0
        if modulation is not None:
            if isinstance(modulation, str):  # a name no mode has: -1, which dsm_controller_init refuses
                cfg.modulation = modes.get(modulation).code if modes.is_known(modulation) else -1
            else:
                cfg.modulation = modulation
        if clock is not None:
            cfg.clock = {"time": 0, "phase": 1}.get(clock, -1)
        if rho_full is not None:
            cfg.rho_full = rho_full
        self.ptr = ffi.new("dsm_controller *")
        rt._check(lib.dsm_controller_init(self.ptr, self.cmodel.ptr, cfg), "dsm_controller_init")
        if self.cmodel.field is not None:
            rt._check(lib.dsm_controller_set_field(self.ptr, self.cmodel.field), "dsm_controller_set_field")
        self.m, self.n, self.d, self.T = self.cmodel.m, self.cmodel.n, self.cmodel.d, self.cmodel.T
        mode = modes.by_code(int(self.ptr.cfg.modulation))
        self.modulation = mode.name if mode is not None else f"code {int(self.ptr.cfg.modulation)}"
        self.clock = "phase" if int(self.ptr.cfg.clock) == 1 else "time"
        self.goal_status = 0
        self.last: TickRecord | None = None
        self._obstacles: tuple[Obstacle, ...] = ()

    def __repr__(self) -> str:
        """One line: real type, sizes, modes, the next tick (no arrays)."""
        return (f"CController({self.rt.real}, K={self.cmodel.K}, T={self.T}, m={self.m}, n={self.n}, "
                f"modulation={self.modulation!r}, clock={self.clock!r}, k={self.k}, "
                f"{self.n_obstacles} obstacles)")

    def _vec(self, cdata: Any, count: int) -> NDArray[np.float64]:
        return np.frombuffer(self.rt.ffi.buffer(cdata, count * self.rt.dtype.itemsize),
                             dtype=self.rt.dtype, count=count).astype(float)

    # state
    @property
    def k(self) -> int:
        return int(self.ptr.k)

    @property
    def phase(self) -> float:
        """Phase s of the next tick (= k with the time clock)."""
        return float(self.ptr.phase)

    @property
    def g1(self) -> NDArray[np.float64]:
        return self._vec(self.ptr.g1, self.d)

    @property
    def g2(self) -> NDArray[np.float64]:
        return self._vec(self.ptr.g2, self.d)

    @property
    def gamma(self) -> float:
        return float(self.ptr.gamma)

    @property
    def last_command(self) -> NDArray[np.float64]:
        return self._vec(self.ptr.last_cmd, self.n)

    @property
    def ik_residual(self) -> float:
        return float(self.ptr.ik_residual)

    @property
    def alpha_eff(self) -> float:
        return float(self.ptr.alpha)

    @property
    def beta_eff(self) -> float:
        return float(self.ptr.beta)

    @property
    def error_count(self) -> int:
        return int(self.ptr.error_count)

    @property
    def avoid(self) -> bool:
        """cfg.avoid: the avoidance stage modulates (else, with obstacles, the tick only measures the clearance)."""
        return bool(self.ptr.cfg.avoid)

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacles last given to :meth:`set_obstacles` and accepted (empty: none)."""
        return self._obstacles

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """dsm_controller_set_obstacles: the list (an empty one clears it); ControllerError with the status
        (DSM_E_NONFINITE / DSM_E_ARG) if refused, the list then unchanged."""
        obs = tuple(obstacles)
        st = self.set_obstacles_status(obs)
        if st != 0:
            raise ControllerError(f"dsm_controller_set_obstacles: {self.rt.status_name(st)}", st)

    def set_obstacles_status(self, obstacles: Sequence[Obstacle], count: int | None = None) -> int:
        """dsm_controller_set_obstacles with ``count`` (default: the list's length; any int32, to check the
        refusals) and the list as given; returns the status."""
        obs = tuple(obstacles)
        n = len(obs) if count is None else int(count)
        arr = self.rt.obstacles(obs) if obs else self.rt.ffi.NULL
        st = int(self.rt.lib.dsm_controller_set_obstacles(self.ptr, arr, n))
        if st == 0:
            self._obstacles = obs[: max(n, 0)]
        return st

    @property
    def n_obstacles(self) -> int:
        return int(self.ptr.n_obstacles)

    def control_points(self) -> list[tuple[int, int, int, bool, float]]:
        """The controller's control points (from init): (carrying joint, joint of A, joint of B or −1 − e for
        effector e's position, hand point, fraction f) each."""
        p = self.ptr
        return [(int(c.joint), int(getattr(c, "from")), int(c.to), bool(c.hand), float(c.f))
                for c in (p.points[i] for i in range(int(p.n_points)))]

    def state(self) -> dict[str, Any]:
        p, d = self.ptr, self.d
        return {
            "k": int(p.k),
            "xi_s1": self._vec(p.s1_xi, d),
            "v_s1": self._vec(p.s1_v, d),
            "v_s2": self._vec(p.s2_v, d),
            "xi_o": self._vec(p.path_xi, d),
            "xdot_o_prev": self._vec(p.path_v_prev, d),
            "last_cmd": self.last_command,
            "g1": self.g1,
            "g2": self.g2,
        }

    def reset(self) -> None:
        self.rt._check(self.rt.lib.dsm_controller_reset(self.ptr), "dsm_controller_reset")
        self.last = None

    def set_goal(self, x: ArrayLike | None = None, theta: ArrayLike | None = None) -> int:
        """dsm_controller_set_goal; returns the status (0, or DSM_E_WORKSPACE = 14 for a goal out of reach,
        which is applied); raises ControllerError on any other failure."""
        rt = self.rt
        ffi = rt.ffi
        if x is not None and self.m == 0:
            raise ControllerError("goal x given but the model is joint-only (m = 0)", 1)
        xp, _xa = (ffi.NULL, None) if x is None else rt._in(x, self.m)
        tp, _ta = (ffi.NULL, None) if theta is None else rt._in(theta, self.n)
        st = int(rt.lib.dsm_controller_set_goal(self.ptr, xp, tp))
        self.goal_status = st
        if st not in (Status.DSM_OK, Status.DSM_E_WORKSPACE, Status.DSM_E_OBSTACLE):
            raise ControllerError(f"dsm_controller_set_goal: {rt.status_name(st)}", st)
        if st == Status.DSM_E_OBSTACLE:
            warnings.warn(ObstacleGoalWarning(
                f"goal x {np.array2string(self.g2[: self.m], precision=4)} puts a hand inside an inflated obstacle "
                "(DSM_E_OBSTACLE): applied, the arm ends at its surface"), stacklevel=2)
        return st

    def set_gamma0(self, gamma0: float) -> None:
        """dsm_controller_set_gamma0: γ0 of the following ticks; ControllerError (DSM_E_ARG) outside
        [0, DSM_GAMMA0_MAX] or not finite, γ0 unchanged."""
        st = int(self.rt.lib.dsm_controller_set_gamma0(self.ptr, float(gamma0)))
        if st != 0:
            raise ControllerError(f"dsm_controller_set_gamma0: {self.rt.status_name(st)}", st)

    def step(self, theta_measured: ArrayLike, hold_on_error: bool = False
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        rt = self.rt
        th = np.asarray(theta_measured, dtype=float).reshape(-1)
        if th.size != self.n:
            raise ControllerError(f"measurement needs {self.n} joint angles, got {th.size}", 1)
        tp, _ta = rt._in(th, self.n)
        cp, ca = rt._out(self.n)
        dp, da = rt._out(self.n)
        k, s = self.k, float(self.ptr.phase)
        st = int(rt.lib.dsm_controller_step(self.ptr, tp, cp, dp))
        cmd, dth = ca[: self.n].astype(float), da[: self.n].astype(float)
        if st != 0:
            self.last = TickRecord.failed(k, self.T, self.m, self.n, cmd, st, rt.status_name(st), s)
            if not hold_on_error:
                raise ControllerError(f"tick {k}: {rt.status_name(st)}", st)
            return cmd, dth
        self.last = self._record(k, th, s)
        return cmd, dth

    def _record(self, k: int, th: NDArray[np.float64], s: float) -> TickRecord:
        p, m, n, d = self.ptr, self.m, self.n, self.d
        w = self._vec(p.w, d)
        return TickRecord(
            k=k,
            tau=float(p.tau),
            theta=self._vec(p.xi_meas, d)[m:],
            x=self._vec(p.xi_meas, d)[:m],
            mean=self._vec(p.xi_dot_o, d),
            var=self._vec(p.var, d),
            W_x=w[:m],
            W_theta=w[m:],
            e=self._vec(p.e, d),
            v_s1=self._vec(p.s1_v, d),
            xi_s1=self._vec(p.s1_xi, d),
            v_s2=self._vec(p.s2_v, d),
            xi_o=self._vec(p.path_xi, d),
            gamma=float(p.gamma),
            xi_dot_d=self._vec(p.xi_dot_d, d),
            J=self._vec(p.jac, m * n).reshape(m, n),
            dtheta_raw=self._vec(p.dtheta_raw, n),
            dtheta=self._vec(p.dtheta, n),
            theta_cmd=self._vec(p.theta_cmd, n),
            phase=s,
            dphase=float(p.dphase),
            # the stage's intermediates are this tick's only when it ran (obstacles set)
            dtheta_eq21=self._vec(p.dtheta_eq21 if p.avoid_run else p.dtheta_raw, n),
            avoid_active=int(p.avoid_active) if p.avoid_run else 0,
            min_clearance=float(p.min_clearance) if p.avoid_run else math.inf,
        )


# ---- reproduce hook ----------------------------------------------------------------------------------
def _model_blob(model: Model, robot: Robot | None, real: Real, gamma0: float, modulation: str | None,
                clock: str = "time") -> bytes:
    """The blob the C engine runs: the reference controller's defaults (those of ``to_blob``) for
    everything the factory call does not give, so that engine="c" and engine="python" run the same numbers."""
    if robot is not None and robot is not model.robot:
        model = dataclasses.replace(model, robot=robot)
    return to_blob(model, real=real, gamma0=gamma0, modulation=modulation, clock=clock)


def _factory(real: Real) -> ControllerFactory:
    def factory(model: Model, robot: Robot | None = None, gamma0: float = DEFAULT_GAMMA0,
                modulation: str | None = None, clock: str = "time", avoid: bool = True) -> CController:
        blob = _model_blob(model, robot, real, gamma0, modulation, clock)
        return CController(blob, real=real, avoid=avoid)

    factory.__name__ = f"c_engine_{real}"
    return factory


def reproduce_c(model: Model, *, real: Real = "f64", **kwargs: Any) -> Trajectory:
    """``dsmod.reproduce`` through the C runtime (``real`` "f64" → build/host, "f32" → build/host-float).

    ``kwargs`` are those of :func:`dsmod.reproduce` by name, except ``engine`` and ``controller_factory``
    (the controller is the C runtime's): TypeError if one of them is given."""
    from ..core.reproduce import reproduce

    for name in ("engine", "controller_factory"):
        if name in kwargs:
            raise TypeError(f"reproduce_c() runs the C runtime; it takes no {name!r} argument")
    traj = reproduce(model, controller_factory=_factory(real), **kwargs)
    traj.engine = "c" if real == "f64" else "c-f32"
    return traj


def _register() -> None:
    from ..core.reproduce import register_engine

    register_engine("c", _factory("f64"))
    register_engine("c-f32", _factory("f32"))


_register()


def _main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - debugging aid
    real = (list(argv) if argv is not None else sys.argv[1:] or ["f64"])[0]
    rt = load(real)
    print(f"libdsm {rt.real} from {rt.build}: maxima K={rt.max_components} n={rt.max_joints} "
          f"E={rt.max_effectors}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
