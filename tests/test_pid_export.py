"""The C export of a PID law (fcsitl/export/lawgen.py): the law itself, its emulation and its self-test."""

from __future__ import annotations

import numpy as np
import pytest

from fcsitl.export import ExportError, export_c
from fcsitl.export.build import compile_selftest, find_cc, run_selftest, write_files
from fcsitl.export.lawgen import emulate_law, law_sequence
from firmware_model import coeffs as schema
from firmware_model.lawspec import ARDUPILOT, PX4
from firmware_model.testing import law_doc

CC = find_cc()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found: cannot build the generated C")

FILES = {
    "px4": lambda: law_doc(
        PX4, {"P": 0.5, "I": 2.0, "D": 0.01, "FF": 0.2, "K": 1.2, "INT_LIM": 0.2}, u_min=-0.5, u_max=0.5
    ),
    "ardu": lambda: law_doc(ARDUPILOT, {"P": 0.5, "I": 2.0, "D": 0.02, "FF": 0.8, "FLTD": 30.0}, axis="roll"),
}


def _c(kind):
    return schema.validate(FILES[kind](), f"{kind}.json")


@pytest.mark.parametrize("kind", FILES)
def test_emulation_in_double_is_the_runtime_law_and_the_sequence_saturates(kind):
    c = _c(kind)
    seq = law_sequence(c)
    assert seq.saturated >= len(seq.u) // 20
    v, u = emulate_law(c, seq.inputs, "float64")
    np.testing.assert_array_equal(v, seq.v)  # the same operations in the same order: bit for bit
    np.testing.assert_array_equal(u, seq.u)


@pytest.mark.parametrize("kind", FILES)
def test_float32_export_is_within_its_tolerance_and_names_the_inputs(kind):
    (e,) = export_c([_c(kind)], prefix=f"pid_{kind}")
    assert 0 < e.accuracy.max_err_u <= e.accuracy.tol_u and e.accuracy.freq_rel_err < 1e-6
    h = e.files[f"pid_{kind}.h"]
    M = f"PID_{kind.upper()}"
    assert f"#define {M}_IN_RATE_CMD 0" in h and f"#define {M}_IN_RATE 1" in h
    assert f'#define {M}_LAW "{PX4 if kind == "px4" else ARDUPILOT}"' in h
    assert e.summary()["realization"].startswith("law-")


def test_sos_is_refused_for_a_law_naming_the_key():
    with pytest.raises(ExportError) as err:
        export_c([_c("px4")], realization="sos")
    msg = str(err.value)
    assert "'law'" in msg and "px4.json" in msg and "\n" not in msg


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("kind", FILES)
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_the_compiled_law_passes_its_selftest(kind, precision, tmp_path):
    (e,) = export_c([_c(kind)], prefix=f"pid_{kind}", precision=precision)
    write_files(e.files, tmp_path)
    res = run_selftest(compile_selftest(tmp_path, e.name, CC), e.name)
    assert res.passed, res.line
    assert res.steps == len(e.sequence.u) and res.saturated == e.sequence.saturated > 0
    if precision == "float64":
        assert res.max_err_u < 1e-12  # the C law is the runtime law, operation for operation
    else:
        assert res.max_err_u <= e.accuracy.tol_u
