"""The C runtime's binding says in one line what is missing: a build directory without the library, a build
of the other precision, a blob the loader refuses (BlobError with the loader's status, as dsmod's own
loaders word it: MESSAGE (CODE))."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from dsmod import cruntime
from dsmod.core.export import BlobError, to_blob
from dsmod.core.model import ModelError
from firmware_util import random_model, runtime


def test_a_build_without_the_library_says_how_to_build_it(tmp_path: Path) -> None:
    with pytest.raises(cruntime.CRuntimeError, match=r"no C runtime build there .*cmake --preset host"):
        cruntime.load("f64", build_dir=tmp_path)
    facts = tmp_path / "firmware" / "dsm_build.json"
    facts.parent.mkdir(parents=True)
    facts.write_text(json.dumps({"real": "f64", "library": str(tmp_path / "firmware" / "libdsm.so")}))
    with pytest.raises(cruntime.CRuntimeError, match=r"libdsm.so not built; run `cmake --build"):
        cruntime.load("f64", build_dir=tmp_path)
    with pytest.raises(cruntime.CRuntimeError, match=r"is a f64 build, f32 was asked for"):
        cruntime.load("f32", build_dir=tmp_path)


def test_a_refused_blob_is_a_blob_error_in_the_loaders_format() -> None:
    import numpy as np

    rt = runtime("f64")
    blob = bytearray(to_blob(random_model(np.random.default_rng(2), None, n=2), real="f64"))
    blob[0] = ord("X")
    with pytest.raises(BlobError) as exc:
        cruntime.CModel(rt, bytes(blob))
    assert exc.value.code == "DSM_E_MAGIC" and str(exc.value).endswith("(DSM_E_MAGIC)")
    # the Python loaders word it the same way
    assert str(BlobError("DSM_E_CRC", "x")) == str(ModelError("DSM_E_CRC", "x")) == "x (DSM_E_CRC)"
