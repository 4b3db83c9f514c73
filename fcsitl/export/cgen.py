"""C99 text for an exported controller: ``NAME.h``, ``NAME.c``, ``NAME_selftest.c``.

Pure functions: they take the realization, the file's metadata and the measured accuracy, and
return strings. The generated code uses static memory only, no libm and no dynamic allocation,
and compiles cleanly with ``cc -std=c99 -Wall -Wextra -Werror -pedantic``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .check import Accuracy, TestSequence, delta_matrix
from .errors import ExportError
from .realize import SosRealization, StateSpaceRealization

#: C99 keywords (6.4.1) plus those of C11/C23 and common macros a header would break.
C_KEYWORDS = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union
    unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic
    _Noreturn _Static_assert _Thread_local alignas alignof bool constexpr false nullptr
    static_assert thread_local true typeof typeof_unqual""".split()
)
#: Longest name: ``NAME_output`` etc. must stay within C99's 31 significant characters for
#: external identifiers (5.2.4.1).
MAX_NAME_LEN = 24
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def c_identifier_problem(name: str) -> str | None:
    """Why ``name`` cannot prefix the generated C identifiers, or ``None`` if it can.

    Examples
    --------
    >>> c_identifier_problem("hinf_pitch") is None
    True
    >>> c_identifier_problem("2fast")
    "'2fast' is not a C identifier (letters, digits and _, not starting with a digit)"
    """
    if not isinstance(name, str) or not name:
        return "the name is empty"
    if not _IDENT.match(name):
        return f"{name!r} is not a C identifier (letters, digits and _, not starting with a digit)"
    if name in C_KEYWORDS:
        return f"{name!r} is a C keyword"
    if name.startswith("_"):
        return f"{name!r} starts with '_' (reserved for the C implementation)"
    if len(name) > MAX_NAME_LEN:
        return (
            f"{name!r} is {len(name)} characters; at most {MAX_NAME_LEN} so that {name}_output etc. "
            "stay within C99's 31 significant characters for external names"
        )
    return None


@dataclass(frozen=True)
class CUnit:
    """Everything the C text needs about one controller."""

    name: str
    precision: str  # "float32" | "float64"
    source: str
    sha256: str
    schema_version: int
    fcsitl_version: str
    method: str
    axis: str
    airframe: str
    sample_rate_hz: float
    dt: float
    u_min: float
    u_max: float
    rate_limit_per_s: float | None
    inputs: list  # [(name, unit)]
    output: tuple  # (name, unit)
    ss: StateSpaceRealization
    sos: SosRealization | None
    accuracy: Accuracy
    sequence: TestSequence
    #: the float64 reference the self-test compares with
    runtime: str = "firmware_model.control.statespace.StateSpaceController"

    @property
    def ctype(self) -> str:
        return "float" if self.precision == "float32" else "double"

    @property
    def macro(self) -> str:
        return self.name.upper()

    @property
    def has_aw(self) -> bool:
        L = self.sos.L if self.sos is not None else self.ss.L
        return bool(np.any(np.asarray(L) != 0.0))


# --------------------------------------------------------------------------- literals


def c_literal(x: float, precision: str) -> str:
    """Exact C literal of ``x`` rounded to ``precision`` (shortest round-trip digits).

    float32 literals carry the ``f`` suffix; a C99 compiler converts them straight to the same
    float (the digits identify it uniquely).
    """
    if precision == "float32":
        with np.errstate(over="ignore"):
            v32 = np.float32(x)
        if not np.isfinite(v32):
            raise ExportError(f"value {x!r} overflows float32")
        return np.format_float_scientific(v32, unique=True, trim="0", exp_digits=2) + "f"
    v64 = np.float64(x)
    if not np.isfinite(v64):
        raise ExportError(f"value {x!r} is not finite")
    return np.format_float_scientific(v64, unique=True, trim="0", exp_digits=2)


def _array_body(values, precision: str, per_line: int = 4, indent: str = "    ") -> str:
    vals = [c_literal(v, precision) for v in np.asarray(values, float).ravel()]
    lines = []
    for i in range(0, len(vals), per_line):
        lines.append(indent + ", ".join(vals[i : i + per_line]) + ",")
    if lines:
        lines[-1] = lines[-1][:-1]
    return "\n".join(lines)


def _array(ctype: str, name: str, size: str, values, precision: str, comment: str, per_line: int = 4) -> str:
    return (
        f"/* {comment} */\nstatic const {ctype} {name}[{size}] = {{\n{_array_body(values, precision, per_line)}\n}};\n"
    )


def c_string(s: str) -> str:
    """A C string literal (ASCII, escaped)."""
    out = []
    for ch in str(s):
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= ord(ch) < 127:
            out.append(ch)
        else:
            out.append("?")
    return '"' + "".join(out) + '"'


def comment_safe(s: str) -> str:
    """Text safe inside a C block comment (no comment terminator, ASCII)."""
    s = str(s).replace("*/", "* /")
    return "".join(ch if 32 <= ord(ch) < 127 else "?" for ch in s)


def realization_tag(u: CUnit) -> str:
    return "sos-df2t" if u.sos is not None else f"ss-{u.ss.form}"


# --------------------------------------------------------------------------- header


def _accuracy_lines(u: CUnit) -> list[str]:
    a = u.accuracy
    span = u.u_max - u.u_min
    return [
        f" * Accuracy ({a.precision} emulation of this code against the float64 runtime on the",
        f" * self-test sequence, {a.steps} steps, {a.saturated} of them in saturation):",
        f" *     max |u error| {a.max_err_u:.2e} (limit {a.tol_u:.2e} = {a.tol_u / span:.0e} of the actuator span)",
        f" *     max |v error| {a.max_err_v:.2e} (unsaturated command)",
        f" *     frequency response of the rounded coefficients: {a.freq_rel_err:.2e} relative (limit {a.tol_freq:.0e})",
        f" *     spectral radius of the rounded state matrix {a.spectral_radius:.9f}, "
        f"of the anti-windup loop {a.spectral_radius_aw:.9f}",
        f" * {u.name}_selftest.c measures the compiled code itself.",
    ]


def _neg(x, p: str) -> str:
    """A literal safe inside any macro expansion (a negative one in parentheses)."""
    s = c_literal(x, p)
    return f"({s})" if s.startswith("-") else s


def _ss_comment_lines(u: CUnit) -> list[str]:
    """The header comment's state-space realization and control law."""
    N, M = u.name, u.macro
    s = u.ss
    lines = [
        f" * Realization:  state space, {comment_safe(s.note)}.",
        " *   The state is z with x_file = T z; A = T^-1 A_file T, B = T^-1 B_file, C = C_file T,",
        " *   L = T^-1 L_file (the same similarity), so the law below, anti-windup included, is the",
        " *   coefficient file's law exactly, up to rounding of the coefficients.",
        " *",
        " * Control law (the firmware runtime's, firmware_model/control/statespace.py):",
        f" *   v  = C z + D in                      {N}_output: unsaturated command",
        f" *   u  = sat(v) to [{M}_U_MIN, {M}_U_MAX]",
        f" *   z+ = A z + B in + L (u_applied - v)  {N}_update: observer-form anti-windup",
        f" *   Delta form: the code stores A - I ({N}_A_minus_I) and computes",
        " *   z+ = z + ((A - I) z + B in + L w), the same law, so that poles near z = 1 (integral",
        " *   action: 1 - 1e-5 in the shipped H-infinity controllers) keep full relative precision.",
        " *   For a library that wants A itself (e.g. arm_mat_vec_mult_f32), add 1 to the diagonal.",
        f" *   {N}_step = output, saturate, update with u_applied = u; returns u.",
    ]
    if not u.has_aw:
        lines.append(" *   The coefficient file has no anti-windup gain: L = 0 and u_applied is not used.")
    lines += [
        f" *   Arrays are row-major: {N}_A_minus_I[i * {M}_N_STATES + k], {N}_B[i * {M}_N_INPUTS + j].",
    ]
    return lines


def _sos_comment_lines(u: CUnit, sos: SosRealization) -> list[str]:
    """The header comment's second-order-section realization (``sos``: ``u.sos``), CMSIS-DSP use
    and anti-windup."""
    N, M = u.name, u.macro
    p = u.precision
    lines = [
        f" * Realization:  second-order sections, {comment_safe(sos.note)}.",
        f" *   {N}_sos_cmsis is in CMSIS-DSP arm_biquad_cascade_df2T_f32 layout, {{b0, b1, b2, a1, a2}}",
        " *   per stage with the feedback ADDED (y = b0 x + d1; d1 = b1 x + a1 y + d2; d2 = b2 x + a2 y),",
        " *   i.e. scipy's a1, a2 negated. It can be handed to CMSIS-DSP unchanged:",
        f" *     arm_biquad_cascade_df2T_init_{'f32' if p == 'float32' else 'f64'}(&S, {M}_N_STAGES, "
        f"{N}_sos_cmsis, state.d);",
        f" *   (CMSIS versions whose init takes a non-const pCoeffs need a cast.) {N}_state_t.d is",
        " *   exactly CMSIS's pState: {d1, d2} per stage.",
        " *",
        " *   Anti-windup: CMSIS only runs the linear filter. The runtime's observer-form anti-windup",
        " *   x+ = A x + B e + L (u_applied - v) is kept exactly by expressing L in the cascade's own",
        f" *   state coordinates ({N}_sos_aw_L, d = S x): after CMSIS produced v for one sample, add",
        f" *   {N}_sos_aw_L[k] * (u_applied - v) to pState[k] for every k. {N}_update does exactly",
        " *   this; with CMSIS you must do it yourself, or you get the plain filter (no anti-windup).",
    ]
    if not u.has_aw:
        lines.append(" *   The coefficient file has no anti-windup gain: the correction is zero.")
    lines += [
        " *",
        f" *   {N}_output = cascade output from the state without advancing it; {N}_update advances",
        " *   it (the same operations, in the same order, as the generic C loop of",
        " *   arm_biquad_cascade_df2T_f32; CMSIS's optimized variants may round differently);",
        f" *   {N}_step = output, saturate, update with u_applied = u; returns u.",
    ]
    return lines


def _header_comment(u: CUnit) -> str:
    """``NAME.h``'s opening comment: what it is, its source, inputs, realization and accuracy."""
    N, M, t = u.name, u.macro, u.ctype
    p = u.precision
    in_list = ", ".join(f"in[{i}] = {nm} [{unit}]" for i, (nm, unit) in enumerate(u.inputs))
    lines = [
        "/*",
        f" * {N}.h -- {comment_safe(u.method)} {comment_safe(u.axis)}-rate controller for "
        f"{comment_safe(u.airframe)}, exported by fcsitl {comment_safe(u.fcsitl_version)}.",
        " * Generated file: do not edit; export again from the coefficient file instead.",
        " *",
        f" * Source:       {comment_safe(u.source)}",
        f" *               sha256 {u.sha256}",
        f" * Precision:    {p} ({t}); sample rate {u.sample_rate_hz:g} Hz: call {N}_step exactly at that rate.",
        f" * Inputs:       {comment_safe(in_list)}",
        f" * Output:       {comment_safe(u.output[0])} [{comment_safe(u.output[1])}], saturated to "
        f"[{M}_U_MIN, {M}_U_MAX]",
        " *",
    ]
    lines += _ss_comment_lines(u) if u.sos is None else _sos_comment_lines(u, u.sos)
    lines += (
        [" *"]
        + _accuracy_lines(u)
        + [
            " *",
            " * Memory: static only, no libm, no allocation. One " + f"{N}_state_t per running controller.",
            " */",
            "",
        ]
    )
    return "\n".join(lines)


def _header_macros(u: CUnit) -> str:
    """``NAME.h``'s macros: provenance, rate, limits, inputs, export accuracy."""
    N, M = u.name, u.macro
    p = u.precision
    out = f"#define {M}_SCHEMA_VERSION {int(u.schema_version)}\n"
    out += f"#define {M}_FCSITL_VERSION {c_string(u.fcsitl_version)}\n"
    out += f"#define {M}_SOURCE_SHA256 {c_string(u.sha256)}\n"
    out += f"#define {M}_METHOD {c_string(u.method)}\n"
    out += f"#define {M}_AXIS {c_string(u.axis)}\n"
    out += f"#define {M}_REALIZATION {c_string(realization_tag(u))}\n"
    out += f"#define {M}_PRECISION {c_string(p)}\n"
    out += f"#define {M}_SAMPLE_RATE_HZ {_neg(u.sample_rate_hz, p)}\n"
    out += f"#define {M}_DT_S {_neg(u.dt, p)}\n"
    out += f"#define {M}_U_MIN {_neg(u.u_min, p)}\n"
    out += f"#define {M}_U_MAX {_neg(u.u_max, p)}\n"
    if u.rate_limit_per_s is not None:
        out += (
            f"/* actuator rate limit from the coefficient file, per second; not applied by {N}_step:\n"
            f"   apply it yourself between {N}_output and {N}_update (u_applied). */\n"
            f"#define {M}_U_RATE_LIMIT_PER_S {_neg(u.rate_limit_per_s, p)}\n"
        )
    out += f"#define {M}_N_INPUTS {len(u.inputs)}\n"
    for i, (nm, _unit) in enumerate(u.inputs):
        out += f"#define {M}_IN_{nm.upper()} {i}\n"
    out += f"#define {M}_HAS_ANTI_WINDUP {1 if u.has_aw else 0}\n"
    out += "/* max |u error| against the float64 runtime measured at export (emulation), and its limit */\n"
    out += f"#define {M}_EXPORT_MAX_ERR {c_literal(u.accuracy.max_err_u, 'float64')}\n"
    out += f"#define {M}_EXPORT_TOL {c_literal(u.accuracy.tol_u, 'float64')}\n\n"
    return out


def _header_arrays(u: CUnit) -> str:
    """``NAME.h``'s coefficient arrays (static const) and the state type."""
    N, M, t = u.name, u.macro, u.ctype
    p = u.precision
    n_in = len(u.inputs)
    out = ""
    if u.sos is None:
        s = u.ss
        n = s.order
        out += f"#define {M}_N_STATES {n}\n\n"
        out += _array(
            t,
            f"{N}_A_minus_I",
            f"{M}_N_STATES * {M}_N_STATES",
            delta_matrix(s),
            p,
            "A - I, row-major (delta form: z+ = z + (A - I) z + B in + L w)",
            per_line=n if n <= 6 else 4,
        )
        out += _array(
            t, f"{N}_B", f"{M}_N_STATES * {M}_N_INPUTS", s.B, p, "B, row-major", per_line=n_in if n_in > 1 else 4
        )
        out += _array(t, f"{N}_C", f"{M}_N_STATES", s.C, p, "C")
        out += _array(t, f"{N}_D", f"{M}_N_INPUTS", s.D, p, "D")
        if u.has_aw:
            out += _array(t, f"{N}_L", f"{M}_N_STATES", s.L, p, "L, anti-windup gain (observer form)")
        out += "\n"
        out += f"typedef struct {{\n    {t} x[{M}_N_STATES]; /* state z in the {s.form} coordinates */\n}} {N}_state_t;\n\n"
    else:
        sos = u.sos
        out += f"#define {M}_N_STAGES {sos.n_stages}\n"
        out += f"#define {M}_N_STATES (2 * {M}_N_STAGES)\n\n"
        out += _array(
            t,
            f"{N}_sos_cmsis",
            f"5 * {M}_N_STAGES",
            sos.cmsis,
            p,
            "CMSIS-DSP df2T coefficients {b0, b1, b2, a1, a2} per stage (one stage a line), feedback added",
            per_line=5,
        )
        out += _array(
            t,
            f"{N}_sos_aw_L",
            f"2 * {M}_N_STAGES",
            sos.L,
            p,
            "anti-windup gain in the cascade state (pState) coordinates",
        )
        out += "\n"
        out += (
            f"typedef struct {{\n    {t} d[2 * {M}_N_STAGES]; /* CMSIS pState layout: {{d1, d2}} per stage */\n"
            f"}} {N}_state_t;\n\n"
        )
    return out


def _header_prototypes(u: CUnit, guard: str) -> str:
    """``NAME.h``'s prototypes (C linkage for C++ callers) and the end of the include guard."""
    N, M, t = u.name, u.macro, u.ctype
    return (
        f'#ifdef __cplusplus\nextern "C" {{ /* {N}.c is C; PX4 and ArduPilot modules are C++ */\n#endif\n\n'
        f"/* Zero the state. Call before the first step. */\n"
        f"void {N}_init({N}_state_t *s);\n"
        f"/* Zero the state again (e.g. on mode switch or arming). */\n"
        f"void {N}_reset({N}_state_t *s);\n"
        f"/* Unsaturated command v from the state and the inputs (in: {M}_N_INPUTS values, in the order\n"
        f"   above). Does not change the state. */\n"
        f"{t} {N}_output(const {N}_state_t *s, const {t} *in);\n"
        f"/* Advance the state one sample; u_applied is the actuator value actually applied (after any\n"
        f"   further limiting or override), fed back for anti-windup as the runtime does. */\n"
        f"void {N}_update({N}_state_t *s, const {t} *in, {t} u_applied);\n"
        f"/* One control cycle: output, saturate to [{M}_U_MIN, {M}_U_MAX], update; returns the saturated\n"
        f"   command. */\n"
        f"{t} {N}_step({N}_state_t *s, const {t} *in);\n\n"
        "#ifdef __cplusplus\n}\n#endif\n\n"
        f"#endif /* {guard} */\n"
    )


def render_header(u: CUnit) -> str:
    """``NAME.h``: macros, coefficient arrays (static const), state type and prototypes."""
    guard = f"{u.macro}_FCSITL_H"
    out = _header_comment(u)
    out += f"#ifndef {guard}\n#define {guard}\n\n"
    out += _header_macros(u)
    out += _header_arrays(u)
    out += _header_prototypes(u, guard)
    return out


# --------------------------------------------------------------------------- source


def render_source(u: CUnit) -> str:
    """``NAME.c``: the reference implementation."""
    N, M, t = u.name, u.macro, u.ctype
    zero = "0.0f" if u.precision == "float32" else "0.0"
    head = (
        f"/* {N}.c -- reference implementation of {N}.h, exported by fcsitl "
        f"{comment_safe(u.fcsitl_version)}. Generated file: do not edit. */\n"
        f'#include "{N}.h"\n\n'
        f"void {N}_reset({N}_state_t *s)\n{{\n    int i;\n"
        f"    for (i = 0; i < {M}_N_STATES; ++i) {{\n        s->{'d' if u.sos is not None else 'x'}[i] = {zero};\n    }}\n}}\n\n"
        f"void {N}_init({N}_state_t *s)\n{{\n    {N}_reset(s);\n}}\n\n"
    )
    if u.sos is None:
        aw = f"        acc += {N}_L[i] * w;\n" if u.has_aw else ""
        body = (
            f"{t} {N}_output(const {N}_state_t *s, const {t} *in)\n{{\n"
            f"    {t} v = {zero};\n    int i;\n"
            f"    for (i = 0; i < {M}_N_STATES; ++i) {{\n        v += {N}_C[i] * s->x[i];\n    }}\n"
            f"    for (i = 0; i < {M}_N_INPUTS; ++i) {{\n        v += {N}_D[i] * in[i];\n    }}\n"
            f"    return v;\n}}\n\n"
            f"/* z+ = z + ((A - I) z + B in + L w), with w = u_applied - v */\n"
            f"static void {N}_advance({N}_state_t *s, const {t} *in, {t} w)\n{{\n"
            f"    {t} next[{M}_N_STATES];\n    int i, k;\n"
            + ("" if u.has_aw else "    (void)w; /* no anti-windup gain in the coefficient file */\n")
            + f"    for (i = 0; i < {M}_N_STATES; ++i) {{\n"
            f"        {t} acc = {zero};\n"
            f"        for (k = 0; k < {M}_N_STATES; ++k) {{\n"
            f"            acc += {N}_A_minus_I[i * {M}_N_STATES + k] * s->x[k];\n        }}\n"
            f"        for (k = 0; k < {M}_N_INPUTS; ++k) {{\n"
            f"            acc += {N}_B[i * {M}_N_INPUTS + k] * in[k];\n        }}\n"
            f"{aw}"
            f"        next[i] = s->x[i] + acc;\n    }}\n"
            f"    for (i = 0; i < {M}_N_STATES; ++i) {{\n        s->x[i] = next[i];\n    }}\n}}\n\n"
        )
    else:
        aw = (
            f"    for (k = 0; k < 2 * {M}_N_STAGES; ++k) {{\n        s->d[k] += {N}_sos_aw_L[k] * w;\n    }}\n"
            if u.has_aw
            else "    (void)w; /* no anti-windup gain in the coefficient file */\n"
        )
        body = (
            f"{t} {N}_output(const {N}_state_t *s, const {t} *in)\n{{\n"
            f"    {t} x = in[0];\n    int k;\n"
            f"    for (k = 0; k < {M}_N_STAGES; ++k) {{\n"
            f"        x = {N}_sos_cmsis[5 * k] * x + s->d[2 * k];\n    }}\n"
            f"    return x;\n}}\n\n"
            f"/* one sample of arm_biquad_cascade_df2T (same operations and order), then the\n"
            f"   anti-windup correction d += L_sos w, with w = u_applied - v */\n"
            f"static void {N}_advance({N}_state_t *s, const {t} *in, {t} w)\n{{\n"
            f"    {t} x = in[0];\n    int k;\n"
            f"    for (k = 0; k < {M}_N_STAGES; ++k) {{\n"
            f"        const {t} *c = &{N}_sos_cmsis[5 * k];\n"
            f"        const {t} y = c[0] * x + s->d[2 * k];\n"
            f"        s->d[2 * k] = (c[1] * x + c[3] * y) + s->d[2 * k + 1];\n"
            f"        s->d[2 * k + 1] = c[2] * x + c[4] * y;\n"
            f"        x = y;\n    }}\n"
            f"{aw}}}\n\n"
        )
    tail = (
        f"void {N}_update({N}_state_t *s, const {t} *in, {t} u_applied)\n{{\n"
        f"    {N}_advance(s, in, u_applied - {N}_output(s, in));\n}}\n\n"
        f"{t} {N}_step({N}_state_t *s, const {t} *in)\n{{\n"
        f"    const {t} v = {N}_output(s, in);\n"
        f"    const {t} u = (v > {M}_U_MAX) ? {M}_U_MAX : ((v < {M}_U_MIN) ? {M}_U_MIN : v);\n"
        f"    {N}_advance(s, in, u - v);\n"
        f"    return u;\n}}\n"
    )
    return head + body + tail


# --------------------------------------------------------------------------- self-test


def render_selftest(u: CUnit) -> str:
    """``NAME_selftest.c``: replays the stored sequence, compares with the runtime, checks reset."""
    N, M, t = u.name, u.macro, u.ctype
    seq = u.sequence
    steps = len(seq.u)
    replay = min(64, steps)
    m = seq.inputs.shape[1]
    tol = u.accuracy.tol_u
    return (
        f"/* {N}_selftest.c -- self-test of {N}.c, exported by fcsitl {comment_safe(u.fcsitl_version)}.\n"
        f" * Feeds the stored input sequence and compares every output with the float64 Python runtime\n"
        f" * ({comment_safe(u.runtime)} on {comment_safe(u.source)}).\n"
        f" * Sequence: {comment_safe(seq.description)}.\n"
        f" * Prints the max error; exits 1 if it exceeds {N.upper()}_SELFTEST_TOL, if an output is not\n"
        f" * finite, or if {N}_reset does not restore the initial behaviour bit for bit.\n"
        f" * Build: cc -std=c99 -Wall -Wextra -Werror -pedantic -O2 {N}.c {N}_selftest.c -o {N}_selftest\n"
        f" */\n"
        f"#include <stdio.h>\n\n"
        f'#include "{N}.h"\n\n'
        f"#define {M}_SELFTEST_STEPS {steps}\n"
        f"#define {M}_SELFTEST_SATURATED {seq.saturated}\n"
        f"#define {M}_SELFTEST_REPLAY {replay}\n"
        f"#define {M}_SELFTEST_TOL {c_literal(tol, 'float64')}\n\n"
        + _array(
            t,
            "st_in",
            f"{M}_SELFTEST_STEPS * {M}_N_INPUTS",
            seq.inputs.reshape(-1),
            u.precision,
            f"inputs, {m} per step, in {N}.h's input order",
        )
        + _array("double", "st_v", f"{M}_SELFTEST_STEPS", seq.v, "float64", "runtime unsaturated command v")
        + _array("double", "st_u", f"{M}_SELFTEST_STEPS", seq.u, "float64", "runtime saturated command u (step)")
        + f"""
static double absdiff(double a, double b)
{{
    const double d = a - b;
    return d < 0.0 ? -d : d;
}}

int main(void)
{{
    {N}_state_t s;
    {t} first[{M}_SELFTEST_REPLAY];
    double err_u = 0.0, err_v = 0.0;
    int k, nonfinite = 0, reset_mismatch = 0, ok;

    {N}_init(&s);
    for (k = 0; k < {M}_SELFTEST_STEPS; ++k) {{
        const {t} *in = &st_in[k * {M}_N_INPUTS];
        const {t} v = {N}_output(&s, in);
        const {t} u = {N}_step(&s, in);
        const double ev = absdiff(v, st_v[k]);
        const double eu = absdiff(u, st_u[k]);
        if (ev != ev || eu != eu || ev > 1e300 || eu > 1e300) {{
            nonfinite = 1;
        }}
        if (ev > err_v) {{
            err_v = ev;
        }}
        if (eu > err_u) {{
            err_u = eu;
        }}
        if (k < {M}_SELFTEST_REPLAY) {{
            first[k] = u;
        }}
    }}
    {N}_reset(&s);
    for (k = 0; k < {M}_SELFTEST_REPLAY; ++k) {{
        if ({N}_step(&s, &st_in[k * {M}_N_INPUTS]) != first[k]) {{
            ++reset_mismatch;
        }}
    }}
    ok = !nonfinite && err_u <= {M}_SELFTEST_TOL && reset_mismatch == 0;
    printf("{N} selftest: steps=%d saturated=%d max_err_u=%.3e max_err_v=%.3e tol=%.3e "
           "nonfinite=%d reset_mismatch=%d %s\\n",
           {M}_SELFTEST_STEPS, {M}_SELFTEST_SATURATED, err_u, err_v, {M}_SELFTEST_TOL,
           nonfinite, reset_mismatch, ok ? "PASS" : "FAIL");
    return ok ? 0 : 1;
}}
"""
    )
