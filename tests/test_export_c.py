"""The generated C: compiles with -std=c99 -Wall -Wextra -Werror -pedantic -O2 and matches the runtime.

Every test here needs a C compiler and is skipped, saying so, when none is found.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from export_samples import di3, hinf_like, lead_lag, stiff22

from fcsitl.cli.main import main
from fcsitl.export import c_literal, export_c
from fcsitl.export.build import CFLAGS, compile_selftest, find_cc, run_selftest, write_files
from firmware_model import coeffs as fc
from firmware_model.control.statespace import StateSpaceController

CC = find_cc()
needs_cc = pytest.mark.skipif(
    CC is None, reason="no C compiler found ($CC unset; cc, gcc, clang not on PATH): cannot build the generated C"
)


def _selftest(e, tmp_path):
    write_files(e.files, tmp_path)
    exe = compile_selftest(tmp_path, e.name, CC)
    return run_selftest(exe, e.name)


@needs_cc
@pytest.mark.parametrize("build", [hinf_like, stiff22, di3, lead_lag])
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_hand_made_controllers_compile_clean_and_pass_their_selftest(build, precision, tmp_path):
    c = fc.validate(build(), f"{build.__name__}.json")
    (e,) = export_c([c], precision=precision)
    res = _selftest(e, tmp_path)
    assert res.passed, res.line
    assert res.steps == len(e.sequence.u) and res.saturated == e.sequence.saturated > 0
    assert res.max_err_u <= e.accuracy.tol_u
    if precision == "float64":
        # double C against the double runtime: only roundoff, far below the float32 figures
        assert res.max_err_u < 1e-8


@needs_cc
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_sos_export_compiles_and_passes(precision, tmp_path):
    c = fc.validate(lead_lag(), "lead_lag.json")
    (e,) = export_c([c], realization="sos", precision=precision)
    res = _selftest(e, tmp_path)
    assert res.passed, res.line
    assert "arm_biquad_cascade_df2T_init_f" in e.files["leadlag_pitch.h"]


@needs_cc
def test_cmsis_recipe_in_the_header_equals_the_reference_step(tmp_path):
    """The documented CMSIS usage (df2T biquad, one sample, then pState += aw_L * (u - v)) run with a
    stand-in of arm_biquad_cascade_df2T_f32 written from the CMSIS equations gives NAME_step's
    outputs bit for bit."""
    c = fc.validate(lead_lag(), "lead_lag.json")
    (e,) = export_c([c], realization="sos", prefix="ll")
    write_files(e.files, tmp_path)
    n = len(e.sequence.u)
    ins = ", ".join(c_literal(x, "float32") for x in e.sequence.inputs[:, 0])
    (tmp_path / "cmsis_recipe.c").write_text(
        f"""#include <stdio.h>
#include "ll.h"
/* stand-in for CMSIS-DSP: y = b0 x + d1; d1 = b1 x + a1 y + d2; d2 = b2 x + a2 y, per stage */
static void df2T(const float *coeffs, int stages, float *state, const float *src, float *dst)
{{
    float x = *src;
    int k;
    for (k = 0; k < stages; ++k) {{
        const float *c = &coeffs[5 * k];
        const float y = c[0] * x + state[2 * k];
        state[2 * k] = (c[1] * x + c[3] * y) + state[2 * k + 1];
        state[2 * k + 1] = c[2] * x + c[4] * y;
        x = y;
    }}
    *dst = x;
}}
static const float in[{n}] = {{ {ins} }};
int main(void)
{{
    ll_state_t ref, cm;
    int k, i, diff = 0;
    ll_init(&ref);
    ll_init(&cm);
    for (k = 0; k < {n}; ++k) {{
        float v, u;
        const float u_ref = ll_step(&ref, &in[k]);
        df2T(ll_sos_cmsis, LL_N_STAGES, cm.d, &in[k], &v);
        u = v > LL_U_MAX ? LL_U_MAX : (v < LL_U_MIN ? LL_U_MIN : v);
        for (i = 0; i < 2 * LL_N_STAGES; ++i) {{
            cm.d[i] += ll_sos_aw_L[i] * (u - v);
        }}
        if (u != u_ref) {{
            ++diff;
        }}
    }}
    printf("diff=%d\\n", diff);
    return diff != 0;
}}
"""
    )
    cmd = [CC, *CFLAGS, "ll.c", "cmsis_recipe.c", "-o", "recipe"]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr, r.stderr
    out = subprocess.run([str(tmp_path / "recipe")], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "diff=0", out.stdout


@needs_cc
def test_update_feeds_back_the_applied_value_like_the_runtime(tmp_path):
    """NAME_output + a rate limit + NAME_update(u_applied) tracks the runtime's update(e, v, u_applied)."""
    c = fc.validate(hinf_like(), "hinf_like.json")
    (e,) = export_c([c], prefix="h")
    seq = e.sequence
    step_max = 0.02  # actuator rate limit per sample
    ctl = StateSpaceController.from_coefficients(c)
    prev, expect = 0.0, []
    for x in seq.inputs:
        v = ctl.output(x)
        u = min(max(v, c.u_min), c.u_max)
        u = min(max(u, prev - step_max), prev + step_max)
        ctl.update(x, v, u)
        expect.append(u)
        prev = u
    expect = np.array(expect)
    assert np.sum(np.abs(np.diff(expect)) >= step_max * (1 - 1e-9)) > 50  # the rate limit is active
    n = len(expect)
    write_files(e.files, tmp_path)
    ins = ", ".join(c_literal(x, "float32") for x in seq.inputs[:, 0])
    exp = ", ".join(c_literal(x, "float64") for x in expect)
    (tmp_path / "applied.c").write_text(
        f"""#include <stdio.h>
#include "h.h"
static const float in[{n}] = {{ {ins} }};
static const double expect[{n}] = {{ {exp} }};
int main(void)
{{
    h_state_t s;
    float prev = 0.0f;
    double worst = 0.0;
    int k;
    h_init(&s);
    for (k = 0; k < {n}; ++k) {{
        const float v = h_output(&s, &in[k]);
        float u = v > H_U_MAX ? H_U_MAX : (v < H_U_MIN ? H_U_MIN : v);
        double d;
        if (u > prev + {c_literal(step_max, "float32")}) u = prev + {c_literal(step_max, "float32")};
        if (u < prev - {c_literal(step_max, "float32")}) u = prev - {c_literal(step_max, "float32")};
        h_update(&s, &in[k], u);
        prev = u;
        d = (double)u - expect[k];
        if (d < 0.0) d = -d;
        if (d > worst) worst = d;
    }}
    printf("%.6e\\n", worst);
    return 0;
}}
"""
    )
    r = subprocess.run([CC, *CFLAGS, "h.c", "applied.c", "-o", "applied"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr, r.stderr
    out = subprocess.run([str(tmp_path / "applied")], capture_output=True, text=True, check=True)
    assert float(out.stdout) <= e.accuracy.tol_u


# --------------------------------------------------------------------------- shipped controllers


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """The shipped coefficient files, designed once for this module."""
    cache = pytest.importorskip("fcsitl.design.cache", reason="fcsitl.design.cache not available")
    return [str(p) for p in cache.shipped_coefficient_files(tmp_path_factory.mktemp("coeffs"))]


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("double", [False, True])
def test_every_shipped_controller_exports_compiles_and_passes(double, shipped, tmp_path, capsys):
    """Every controller fcsitl.design.cache.shipped_coefficient_files() returns, through the CLI."""
    files = shipped
    assert files
    out = tmp_path / "c"
    argv = ["export", *files, "--target", "c", "-o", str(out), "--run-selftest", "--json"]
    rc = main(argv + (["--double"] if double else []))
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0, rep
    assert len(rep["controllers"]) == len(files)
    methods = {r["method"] for r in rep["controllers"]}
    assert {"hinf", "lsdp", "di"} <= methods
    for r in rep["controllers"]:
        st = r["selftest"]
        assert st["passed"] and st["saturated"] > 0, st
        assert st["max_err_u"] <= r["tol_u"]
        for f in r["files"]:
            assert (out / f.split("/")[-1]).exists()
    assert len(rep["files_written"]) == 3 * len(files)
    # what else the command leaves: the compiled self-tests, listed (issue 26: "wrote 3 files" and a binary)
    left = {p.name for p in out.iterdir()}
    listed = {Path(f).name for f in [*rep["files_written"], *rep["binaries_written"]]}
    assert left == listed and len(rep["binaries_written"]) == len(files)


@pytest.mark.slow
@needs_cc
def test_shipped_single_input_controllers_as_sos(shipped, tmp_path, capsys):
    """SOS export of the shipped H∞ and LSDP controllers: in double precision it passes; in float32 the
    guard refuses them, naming the check (their integrator-like poles at 1 - 1e-5 do not survive
    the DF2T coefficient rounding)."""
    files = [f for f in shipped if fc.load(f).B.shape[1] == 1 and fc.load(f).method in ("hinf", "lsdp")]
    assert files
    rc = main(
        ["export", *files, "-o", str(tmp_path / "sos"), "--realization", "sos", "--double", "--run-selftest", "--json"]
    )
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and all(r["selftest"]["passed"] for r in rep["controllers"])
    rc = main(["export", files[0], "-o", str(tmp_path / "sos32"), "--realization", "sos"])
    err = capsys.readouterr().err
    assert rc == 2 and "refused" in err and "float32" in err


@needs_cc
def test_header_links_from_cpp_and_survives_fma_contraction(tmp_path):
    """PX4 and ArduPilot modules are C++: the header must be usable from C++ (extern "C"). And a target
    compiler that fuses multiply-adds (-ffp-contract=fast, -march=native) stays within tolerance."""
    import shutil

    cxx = shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
    c = fc.validate(hinf_like(), "hinf_like.json")
    (e,) = export_c([c], prefix="hp")
    write_files(e.files, tmp_path)
    try:
        exe = compile_selftest(tmp_path, "hp", CC, extra_flags=("-ffp-contract=fast", "-march=native"))
    except Exception as err:  # a compiler without these GCC/clang flags
        pytest.skip(f"compiler does not take -ffp-contract=fast -march=native: {err}")
    res = run_selftest(exe, "hp")
    assert res.passed, res.line
    if cxx is None:
        pytest.skip('no C++ compiler found: the extern "C" check needs one')
    (tmp_path / "use.cpp").write_text(
        '#include "hp.h"\nint main() { hp_state_t s; hp_init(&s); float e = 0.1f;\n'
        "  return hp_step(&s, &e) > HP_U_MAX; }\n"
    )
    r = subprocess.run([CC, *CFLAGS, "-c", "hp.c", "-o", "hp.o"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr, r.stderr
    r = subprocess.run(
        [cxx, "-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "use.cpp", "hp.o", "-o", "use"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0 and not r.stderr, r.stderr
    assert subprocess.run([str(tmp_path / "use")]).returncode == 0


def _mu_pitch_reduced(K, order):
    from fcsitl.airframe import load_airframe
    from fcsitl.design.pipeline import to_document

    af = load_airframe()
    return to_document("mu", af.axis("pitch"), K, airframe=af, rate_hz=af.loop_rate_hz, order=order)


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("order", [None, 8], ids=["full", "reduced8"])
def test_mu_controllers_export_compile_and_pass(order, tmp_path, mu_pitch_doc, mu_pitch_dk):
    """µ-synthesis controllers: the polished one `fcsitl design --method mu` writes (order 6), and
    the D-K iteration's own controller (order 10 after the quick profile's 3 iterations) reduced
    to 8 states by balanced truncation."""
    pytest.importorskip("fcsitl.design.musyn", reason="µ-synthesis (fcsitl.design.musyn) has not landed yet")
    if order is not None:
        pytest.importorskip(
            "fcsitl.design.reduce", reason="controller reduction (fcsitl.design.reduce) has not landed yet"
        )
    # the D-K run of `fcsitl design --method mu --axis pitch`, shared with test_musyn_pitch (conftest)
    _, info = mu_pitch_dk
    assert info["dk_controller"].nstates > 8  # a reduction that removes states
    out = mu_pitch_doc if order is None else _mu_pitch_reduced(info["dk_controller"], order)
    c = fc.validate(out.doc, f"mu_pitch_{order or 'full'}.json")
    (e,) = export_c([c], prefix="mu_pitch")
    res = _selftest(e, tmp_path)
    assert res.passed, res.line
