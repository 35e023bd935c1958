"""The cffi declarations are the public headers preprocessed (dsmod.cruntime.binding.cdef_source): what a
header declares is in the binding, with the build's definitions, and the C constructs cffi cannot parse
(attributes, static assertions, inline function bodies) do not stop it."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cffi
import pytest
from dsmod.cruntime.binding import cdef_source
from firmware_util import runtime

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) to preprocess the headers")

DEFS_F64 = [("DSM_MAX_COMPONENTS", "16"), ("DSM_MAX_JOINTS", "16"), ("DSM_MAX_EFFECTORS", "2")]


def header_functions(include: Path) -> dict[str, str]:
    """Function name → header, for every function the headers dsm/dsm.h includes declare (header text)."""
    umbrella = (include / "dsm" / "dsm.h").read_text()
    out: dict[str, str] = {}
    for h in re.findall(r'#include "dsm/(\w+\.h)"', umbrella):
        text = re.sub(r"/\*.*?\*/", "", (include / "dsm" / h).read_text(), flags=re.S)
        out |= {name: h for name in re.findall(r"^[A-Za-z_][\w \t*]*?\b(dsm_\w+)\s*\(", text, flags=re.M)}
    return out


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_every_function_of_the_public_headers_is_bound(repo: Path, real: str) -> None:
    rt = runtime(real)
    funcs = header_functions(repo / "firmware" / "include")
    assert len(funcs) > 20, funcs
    missing = {name: h for name, h in funcs.items() if not hasattr(rt.lib, name)}
    assert not missing, f"declared in the headers, absent from the binding: {missing}"


@pytest.mark.parametrize(("defs", "real"), [(DEFS_F64, "double"), (DEFS_F64 + [("DSM_REAL_FLOAT", "1")], "float")])
def test_the_build_definitions_reach_the_declarations(repo: Path, defs: list[tuple[str, str]], real: str) -> None:
    ffi = cffi.FFI()
    ffi.cdef(cdef_source(repo / "firmware" / "include", defs))
    assert ffi.typeof("dsm_real").cname == real
    small = [("DSM_MAX_COMPONENTS", "3"), ("DSM_MAX_JOINTS", "5"), ("DSM_MAX_EFFECTORS", "1")]
    ffi2 = cffi.FFI()
    ffi2.cdef(cdef_source(repo / "firmware" / "include", small))
    fields = dict(ffi2.typeof("dsm_model").fields)
    assert fields["prior"].type.length == 3 and fields["start"].type.length == 3 + 5


def test_constructs_cffi_cannot_parse_are_removed(tmp_path: Path) -> None:
    inc = tmp_path / "include"
    (inc / "dsm").mkdir(parents=True)
    (inc / "dsm" / "dsm.h").write_text(
        "#include <stdint.h>\n"
        "#include <stddef.h>\n"
        "#define DSM_NODISCARD __attribute__((warn_unused_result))\n"
        "typedef struct dsm_thing { int32_t a; double b[DSM_N]; } dsm_thing;\n"
        '_Static_assert(sizeof(dsm_thing) > 4, "dsm_thing has its fields");\n'
        "DSM_NODISCARD int dsm_use(const dsm_thing *t, size_t n);\n"
        "static inline int dsm_twice(int x) { if (x) { return 2 * x; } return 0; }\n"
        "typedef enum dsm_e { DSM_A = 1, DSM_B = DSM_N } dsm_e;\n"
    )
    src = cdef_source(inc, [("DSM_N", "7")])
    assert "uint32_t" not in src.replace("int32_t a", ""), "system header typedefs leaked into the cdef"
    for gone in ("__attribute__", "_Static_assert", "static", "inline", "return"):
        assert gone not in src, (gone, src)
    ffi = cffi.FFI()
    ffi.cdef(src)
    assert ffi.typeof("dsm_thing").fields[1][1].type.length == 7
    assert re.search(r"\bint dsm_use\(const dsm_thing \*t, size_t n\);", src), src
    assert re.search(r"\bint dsm_twice\(int x\);", src), src
    assert dict(ffi.typeof("dsm_e").relements) == {"DSM_A": 1, "DSM_B": 7}


@pytest.mark.parametrize("real", ["f64", "f32"])
def test_the_compiled_binding_has_what_the_library_reports(real: str) -> None:
    """The struct sizes the C compiler of the module gives are those of the library."""
    rt = runtime(real)
    assert rt.ffi.sizeof("dsm_model") == rt.lib.dsm_info_sizeof_model()
    assert rt.ffi.sizeof("dsm_controller") == rt.lib.dsm_info_sizeof_controller()
    assert rt.ffi.sizeof("dsm_real") == rt.lib.dsm_info_real_size()
